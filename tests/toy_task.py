"""A toy task registered from the test tree by following ``docs/ADDING_A_TASK.md``.

Steps 2-4 of that guide: the env (here the peg task's model with a loose 1 mm clearance, so
no new MJCF is needed) and its scripted expert. :data:`SPEC` is step 5's one registry line;
``tests/test_registry.py`` registers it with :func:`gromp_envs.register_task`.
"""

from __future__ import annotations

from typing import Any

from gromp_envs.experts.peg_insertion import PegInsertionExpert
from gromp_envs.tasks.peg_insertion import PegInsertionEnv
from gromp_envs.tasks.registry import TaskSpec

#: Radial clearance of the toy task's hole (m).
LOOSE_CLEARANCE = 0.001


class LoosePegEnv(PegInsertionEnv):
    """The hex peg task with a 1 mm radial clearance (step 3: a GrompEnv subclass)."""

    def __init__(self, *, clearance: float = LOOSE_CLEARANCE, **kwargs: Any) -> None:
        super().__init__(clearance=clearance, **kwargs)


class LoosePegExpert(PegInsertionExpert):
    """Step 4: the scripted expert (the peg expert's plan fits the loose hole as well)."""

    name = "loose-peg-expert"


#: Step 5: the task's one registry entry.
SPEC = TaskSpec(
    "loose-peg",
    "gromp_tests/LoosePeg-v0",
    "loose-peg",
    "tests.toy_task:LoosePegEnv",
    "tests.toy_task:LoosePegExpert",
    clearance=LOOSE_CLEARANCE,
    judge="as PegInsertion-v1",
    max_episode_steps=128,
)
