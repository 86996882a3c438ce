"""Batched SE(3) / SO(3) helpers: the public home of the SE(3) math for policy code.

The functions live in :mod:`gromp_envs.geometry` (the lowest layer, so the envs need nothing
from :mod:`gromp_policies`); this module re-exports them under the same names. See
:mod:`gromp_envs.geometry` for the conventions (``T_ab``, twists ``[omega, v]``, pose9,
``inhand_se2``).
"""

from gromp_envs import geometry
from gromp_envs.geometry import *  # noqa: F403  (the public names, listed in geometry.__all__)

__all__ = list(geometry.__all__)
