"""The fake GrOMP env now ships as :mod:`gromp_policies.testing`; kept for old imports."""

from gromp_policies.testing import CELL_PITCH_MM, SHEAR_SHAPE, FakeAssemblyEnv

__all__ = ["CELL_PITCH_MM", "SHEAR_SHAPE", "FakeAssemblyEnv"]
