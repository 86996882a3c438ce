"""GrOMP gym environments: precise assembly in a slip-prone grasp with tactile sensing.

Importing this package registers the environments with Gymnasium::

    import gymnasium as gym
    import gromp_envs  # noqa: F401

    env = gym.make("gromp_envs/PegInsertion-v1")

The tasks are the :class:`~gromp_envs.tasks.registry.TaskSpec` entries of
:mod:`gromp_envs.tasks.registry` (``gromp_envs.TASKS``), with those of installed packages that
declare a ``gromp_gym.tasks`` entry point (:mod:`gromp_envs.plugins`).
"""

#: Version of the ``gromp-gym`` distribution (``gromp_policies.__version__`` is the same).
__version__ = "0.1.0"

# Registers every task of the registry (gromp_envs/tasks/registry.py) with Gymnasium.
# Tasks of other installed packages (entry-point group "gromp_gym.tasks", gromp_envs.plugins).
from gromp_envs.plugins import TASK_GROUP, load_plugins  # noqa: E402
from gromp_envs.tasks.registry import TASKS, TaskSpec, register_task  # noqa: E402

load_plugins(TASK_GROUP)

__all__ = ["TASKS", "TaskSpec", "__version__", "register_task"]
