"""``benchmarks.runner.run_episode``: the one episode loop of every study."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401
from benchmarks.runner import predict_actor, run_episode


class Recorder:
    """A kinematic env that records the order of the calls it sees."""

    def __init__(self, judge: bool, end_at: int = 5, success_at_end: bool = True):
        self.judge, self.end_at, self.success_at_end = judge, end_at, success_at_end
        self.calls: list[str] = []
        self.unwrapped = self

    def reset(self, seed=None):
        self.calls.append(f"reset {seed}")
        self.t = 0
        return {"t": 0}, {}

    def step(self, action):
        self.t += 1
        self.calls.append(f"step {action}")
        done = self.t >= self.end_at
        return {"t": self.t}, 0.0, done, False, {"is_success": done and self.success_at_end}

    def check_success(self):
        self.calls.append("judge")
        return self.judge


def test_order_of_seeding_reset_acting_and_judging():
    env = Recorder(judge=False)
    firsts = []

    def act(obs, info, first):
        firsts.append(first)
        return obs["t"]

    ep = run_episode(
        env,
        act,
        7,
        prepare=lambda: env.calls.append("prepare"),
        on_reset=lambda obs, info: env.calls.append("on_reset"),
        on_step=lambda a, obs, r, term, trunc, info: env.calls.append(f"on_step {a}"),
    )
    assert env.calls[:4] == ["prepare", "reset 7", "on_reset", "step 0"]
    assert env.calls[-2:] == ["on_step 4", "judge"] and firsts == [True] + [False] * 4
    # the judge decides, not the last step's flag; judge=False keeps the flag
    assert (ep.steps, ep.success, ep.terminated, ep.truncated) == (5, False, True, False)
    assert run_episode(Recorder(judge=False), act, 0, judge=False).success is True


def test_max_steps_stops_before_the_time_limit():
    ep = run_episode(Recorder(judge=True, end_at=50), lambda o, i, f: 0, 1, max_steps=3)
    assert (ep.steps, ep.success, ep.terminated, ep.truncated) == (3, True, False, False)


@pytest.mark.parametrize("task", ["PegInsertion", "USBInsertion"])
def test_a_scripted_expert_through_the_runner_is_judged_by_the_env(task):
    from gromp_envs.data import attempt_seeds
    from gromp_envs.experts import make_expert

    env = gym.make(f"gromp_envs/{task}-v1", tactile="direct")
    expert = make_expert(env)
    env_seed, expert_seed = attempt_seeds(0, 0)
    poses = []
    ep = run_episode(
        env,
        predict_actor(expert),
        env_seed,
        on_reset=lambda obs, info: expert.reset(seed=expert_seed),
        on_step=lambda *step: poses.append(np.asarray(step[-1]["T_so"])),
    )
    assert ep.success and ep.terminated and ep.steps == len(poses)
    assert ep.success == env.unwrapped.check_success() == bool(ep.info["is_success"])
    env.close()
