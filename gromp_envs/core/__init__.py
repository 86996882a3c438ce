"""Shared simulation core of the GrOMP envs: base env, hand controller, MJCF composition, physics
read-outs and the tactile-sensor adapter."""

from gromp_envs.core.base import GrompEnv
from gromp_envs.core.controller import HandController, ImpedanceGains
from gromp_envs.core.physics import PadContact, Physics

__all__ = ["GrompEnv", "HandController", "ImpedanceGains", "PadContact", "Physics"]
