"""GrOMP gym environments: precise assembly in a slip-prone grasp with tactile sensing.

Importing this package registers the environments with Gymnasium::

    import gymnasium as gym
    import gromp_envs  # noqa: F401

    env = gym.make("gromp_envs/PegInsertion-v0")
"""
