"""Synthetic demonstrations for the learning code: now in :mod:`gromp_policies.testing` (the
policy side's fixtures); kept here for old imports."""

from gromp_policies.testing import make_synthetic_episodes

__all__ = ["make_synthetic_episodes"]
