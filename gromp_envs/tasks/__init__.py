"""GrOMP task environments, one module per task (see :mod:`gromp_envs.core.base`)."""
