"""The refactor guard itself: the per-task digest is deterministic and covers every rollout."""

from benchmarks import behaviour_digest


def test_digest_is_deterministic_and_the_rollouts_succeed():
    a = behaviour_digest.task_digest("peg")
    b = behaviour_digest.task_digest("peg")
    assert a == b
    digest, successes, lengths = a
    assert len(digest) == 64 and len(successes) == len(lengths) == 3
    assert successes[:2] == [True, True] and min(lengths) > 10


def test_the_projection_study_fingerprints_with_the_same_digest():
    """The projection study's cache fingerprint is this module's per-step episode digest: the
    same on a rerun, another for another seed or another simulator (the lab rung)."""
    from benchmarks import projection_study as ps

    first = ps.physics_fingerprint("peg", 0, "direct")
    assert ps.physics_fingerprint("peg", 0, "direct") == first
    assert ps.physics_fingerprint("peg", 1, "direct") != first
    assert ps.physics_fingerprint("peg", 0, "direct", realism="lab") != first
    from gromp_envs.experts import make_expert

    env = ps.study_env("peg", "default", 256, "direct", "ideal")
    try:
        full = behaviour_digest.expert_episode_digest(
            env, make_expert(env), *ps.attempt_seeds(0, 0)
        )
    finally:
        env.close()
    assert full[:16] == first and len(full) == 64
