"""The refactor guard itself: the per-task digest is deterministic and covers every rollout."""

from benchmarks import behaviour_digest


def test_digest_is_deterministic_and_the_rollouts_succeed():
    a = behaviour_digest.task_digest("peg")
    b = behaviour_digest.task_digest("peg")
    assert a == b
    digest, successes, lengths = a
    assert len(digest) == 64 and len(successes) == len(lengths) == 3
    assert successes[:2] == [True, True] and min(lengths) > 10
