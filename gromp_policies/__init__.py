"""GrOMP policy side: SE(3) math, the PGA task manifold, the bandit and ``GrOMPWrapper``.

Kept light on purpose (no torch here): ``gromp_policies.diffusion`` and
``gromp_policies.inhand`` import torch when they are imported themselves.
"""

__version__ = "0.1.0"
