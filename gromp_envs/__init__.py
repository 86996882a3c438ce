"""GrOMP gym environments: precise assembly in a slip-prone grasp with tactile sensing.

Importing this package registers the environments with Gymnasium::

    import gymnasium as gym
    import gromp_envs  # noqa: F401

    env = gym.make("gromp_envs/PegInsertion-v0")
"""

from gymnasium.envs.registration import register

#: Version of the ``gromp-gym`` distribution (``gromp_policies.__version__`` is the same).
__version__ = "0.1.0"

register(
    id="gromp_envs/PegInsertion-v0",
    entry_point="gromp_envs.tasks.peg_insertion:PegInsertionEnv",
    max_episode_steps=256,
)

register(
    id="gromp_envs/NutThreading-v0",
    entry_point="gromp_envs.tasks.nut_threading:NutThreadingEnv",
    max_episode_steps=256,
)

register(
    id="gromp_envs/USBInsertion-v0",
    entry_point="gromp_envs.tasks.usb_insertion:USBInsertionEnv",
    max_episode_steps=256,
)

register(
    id="gromp_envs/BatteryCover-v0",
    entry_point="gromp_envs.tasks.battery_cover:BatteryCoverEnv",
    max_episode_steps=256,
)
