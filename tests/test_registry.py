"""The task registry: every task table derives from it; a toy task added by the guide's steps."""

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

import gromp_envs
from gromp_envs.tasks import registry
from gromp_envs.tasks.registry import TASKS, TaskSpec, get_task, register_task, task_index
from tests import toy_task

BUILTIN_NAMES = ("peg", "nut", "usb", "battery")


def test_builtin_tasks_in_order():
    assert tuple(TASKS)[:4] == BUILTIN_NAMES  # seeds derive from this order
    assert [task_index(n) for n in BUILTIN_NAMES] == [0, 1, 2, 3]
    for spec in registry.BUILTIN:
        assert gym.spec(spec.env_id).entry_point == spec.entry_point
        assert spec.clearance > 0 and spec.judge
        assert get_task(spec.slug) is get_task(spec.env_id) is TASKS[spec.name]
        assert spec.env_class().__name__ == spec.entry_point.split(":")[1]
        assert spec.expert_class().__name__ == spec.expert.split(":")[1]


def test_tables_derive_from_registry():
    from benchmarks import config, projection_study
    from gromp_envs.data import TASKS as data_tasks
    from gromp_envs.experts import EXPERTS

    assert data_tasks is TASKS and gromp_envs.TASKS is TASKS
    assert dict(config.TASK_ENV_IDS) == {n: t.env_id for n, t in TASKS.items()}
    assert dict(projection_study.TASK_IDS) == dict(config.TASK_ENV_IDS)
    assert dict(projection_study.CLEARANCE) == {n: t.clearance for n, t in TASKS.items()}
    assert dict(EXPERTS) == {t.env_id: t.expert for t in TASKS.values()}


def test_register_refuses_clashes():
    with pytest.raises(TypeError):
        register_task("peg")
    register_task(TASKS["peg"])  # the same spec again: no-op
    clash = TaskSpec("peg", "x/Y-v0", "y", "a:B", "a:C", clearance=1e-3)
    with pytest.raises(ValueError, match="name"):
        register_task(clash)
    assert TASKS["peg"].env_id == "gromp_envs/PegInsertion-v1"


@pytest.fixture
def toy():
    spec = register_task(toy_task.SPEC)  # step 5 (out of tree: register_task instead of BUILTIN)
    try:
        yield spec
    finally:
        registry.unregister_task(spec.name)


def test_toy_task_follows_the_guide(toy, capsys):
    from benchmarks import config, experts, projection_study
    from gromp_envs.data import get_task as data_get_task
    from gromp_envs.data.collect import build_parser
    from gromp_envs.experts import make_expert

    # step 6: the env passes Gymnasium's checker and the expert solves it in both styles
    env = gym.make(toy.env_id, tactile="direct")
    try:
        assert isinstance(env.unwrapped, toy_task.LoosePegEnv)
        assert env.spec.max_episode_steps == 128
        check_env(env.unwrapped, skip_render_check=True)
        assert isinstance(make_expert(env), toy_task.LoosePegExpert)
        assert len(env.unwrapped.physics_digest) == 16
    finally:
        env.close()
    assert experts.main(["--tasks", toy.name, "--episodes", "1", "--styles", "clean"]) == 0
    assert "success 100.0%" in capsys.readouterr().out

    # step 8: datasets, CLI choices and the sweep's tables know the task without other edits
    assert data_get_task("loose-peg") is toy
    assert toy.dataset_id() == "gromp/loose-peg/expert-v0"
    assert build_parser().parse_args(["--task", toy.name]).task == toy.name
    assert config.TASK_ENV_IDS[toy.name] == toy.env_id
    assert projection_study.CLEARANCE[toy.name] == toy_task.LOOSE_CLEARANCE
    assert config.SweepConfig(tasks=(toy.name,)).tasks == (toy.name,)  # validated on creation


def test_unregister_removes_the_toy():
    assert "loose-peg" not in TASKS
    assert toy_task.SPEC.env_id not in gym.registry


@pytest.mark.parametrize("spec", registry.BUILTIN, ids=lambda s: s.name)
def test_revised_physics_is_v1_and_v0_is_refused_naming_it(spec):
    """The env ids carry the physics' version; the old id is not silently today's physics."""
    assert spec.env_id.endswith("-v1")
    old = spec.env_id[: -len("v1")] + "v0"
    with pytest.raises(gym.error.DeprecatedEnv, match=spec.env_id.split("/")[1]):
        gym.make(old)
    doc = spec.env_class().__doc__
    assert "## Version History" in doc and "* v1:" in doc and "* v0:" in doc
