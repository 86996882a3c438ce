"""benchmarks.bandit_protocol: the bandit replay and a tiny end-to-end run."""

import json

import numpy as np
import pytest

from benchmarks import bandit_protocol
from gromp_policies.bandit import ManifoldBandit


def test_replay_gives_each_arm_its_own_outcome_on_the_trials_seed():
    rng = np.random.default_rng(0)
    outcomes = rng.random((7, 30)) < np.array([0, 0.2, 0.3, 0.5, 0.6, 0.7, 0.9])[:, None]
    q0 = [0.0, 0.6, 0.5, 0.4, 0.3, 0.2, 0.0]
    runs = bandit_protocol.replay_bandit(
        outcomes, lambda s: ManifoldBandit.from_prior(q0, seed=s), runs=3, seed=1
    )
    assert len(runs) == 3
    for r in runs:
        assert sorted(r["order"]) == list(range(30))  # every seed once, in its own order
        for arm, ok, t in zip(r["arms"], r["successes"], r["order"], strict=True):
            assert ok == bool(outcomes[arm, t])
        assert len(r["values"]) == 31
    assert runs[0]["order"] != runs[1]["order"]
    again = bandit_protocol.replay_bandit(
        outcomes, lambda s: ManifoldBandit.from_prior(q0, seed=s), runs=3, seed=1
    )
    assert again == runs  # deterministic under the seed
    table = {None: list(outcomes[6])} | {d: list(outcomes[d]) for d in range(7)}
    summary = bandit_protocol.summarise(table, runs)
    assert summary["best_fixed_dim"] == int(np.argmax(outcomes.mean(1)))
    assert all(g >= 0 for g in summary["greedy_gap"])
    md = bandit_protocol.markdown(
        summary,
        {
            "task": "peg",
            "setting": "ours",
            "method": "default",
            "rule": "ucb",
            "trials": 30,
            "runs": 3,
            "demos": 20,
        },
    )
    assert "fixed dim 6" in md and "DP alone" in md and "[" in md


def test_versus_dp_pairs_each_run_with_the_dp_on_the_same_seeds():
    dp = [False, False, True, True]
    summary = {
        "task": "peg",
        "table": {"None": dp},
        # run 0 visits seeds 3, 0, 2, 1: bandit T, T, F, F against DP T, F, T, F
        "runs_detail": [{"order": [3, 0, 2, 1], "successes": [True, True, False, False]}],
    }
    rows = bandit_protocol.versus_dp([summary, {**summary, "task": "usb"}])
    assert [(t, r) for t, r, _ in rows] == [("peg", 0), ("usb", 0), ("all", 0)]
    peg, pooled = rows[0][2], rows[-1][2]
    assert (peg.both, peg.only_a, peg.only_b, peg.neither) == (1, 1, 1, 1)
    assert pooled.pairs == 8 and (pooled.only_a, pooled.only_b) == (2, 2)
    first2 = bandit_protocol.versus_dp([summary], horizon=2)[0][2]
    assert (first2.both, first2.only_a, first2.only_b, first2.neither) == (1, 1, 0, 0)
    with pytest.raises(ValueError, match="no outcome table"):
        bandit_protocol.versus_dp([{"task": "peg", "runs_detail": []}])


def test_tiny_protocol_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    out = tmp_path / "bp"
    args = [
        "--task",
        "peg",
        "--trials",
        "2",
        "--runs",
        "2",
        "--demos",
        "3",
        "--profile",
        "tiny",
        "--out",
        str(out),
        "--data-dir",
        str(tmp_path / "data"),
    ]
    assert bandit_protocol.main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 2 and len(summary["bandit_success"]) == 2
    assert set(summary["rates"]) == {"None", *map(str, range(7))}
    assert (out / "bandit_protocol.png").is_file() and (out / "tables.md").is_file()
    rows = (out / "outcomes.jsonl").read_text().splitlines()
    assert len(rows) == 16
    # a rerun resumes: nothing left to run, the same tables
    before = (out / "tables.md").read_text()
    assert bandit_protocol.main(args) == 0
    assert (out / "outcomes.jsonl").read_text().splitlines() == rows
    assert (out / "tables.md").read_text() == before
    # the outcome table and the prior are kept, so other rules can be replayed on them
    from benchmarks import bandit_rules

    label, table, q0 = bandit_rules.load_table(out)
    assert label == "peg (ours, default, ideal)" and table.shape == (7, 2) and q0.shape == (7,)
    assert table.tolist() == [summary["table"][str(d)] for d in range(7)]
    assert bandit_rules.main(["--runs", "5", "--tables", str(out)]) == 0
    assert bandit_protocol.main(["--versus-dp", str(out), str(out), "--horizon", "1"]) == 0
    old = {k: v for k, v in summary.items() if k not in ("table", "q0")}
    (tmp_path / "old.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match="no outcome table and prior"):
        bandit_rules.load_table(tmp_path / "old.json")
    # the folder as a committed record: the replay of its table is what summary.json holds
    from benchmarks import bandit_protocol_results as results

    record = results.record_from_dir(out)
    assert record["table"]["None"] == "".join("1" if x else "0" for x in summary["table"]["None"])
    replayed = results.summary_of(record)
    assert replayed["bandit_greedy"] == summary["bandit_greedy"]
    assert replayed["rates"] == summary["rates"]
    file = tmp_path / "results.json"
    assert results.main(["collect", "tiny", str(out), "--file", str(file)]) == 0
    block = results.markdown(results.load(file)["tiny"])
    assert block.startswith("| task | DP alone |") and "| peg | " in block
    with pytest.raises(ValueError, match="no block 'other'"):
        results.main(["markdown", "other", "--file", str(file)])
    # a summary whose recorded runs the replay does not give is refused
    summary["runs_detail"][0]["greedy"] = (summary["runs_detail"][0]["greedy"] + 1) % 7
    (out / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ValueError, match="does not give the runs summary.json recorded"):
        results.record_from_dir(out)


def test_a_folder_of_another_method_is_refused(tmp_path, monkeypatch):
    """Outcomes are keyed by (dim, trial, seed) only: the kernel's identity check refuses to
    reuse a folder recorded with another method (or policy, rung, simulator)."""
    import pytest

    monkeypatch.setenv("MUJOCO_GL", "egl")
    out = tmp_path / "bp"
    args = ["--task", "peg", "--trials", "2", "--runs", "1", "--demos", "3", "--profile", "tiny"]
    args += ["--out", str(out), "--data-dir", str(tmp_path / "data")]
    assert bandit_protocol.main(args) == 0
    ident = json.loads((out / "identity.json").read_text())
    assert ident["method"] == "default" and len(ident["policy"]) == 16
    with pytest.raises(ValueError, match="method: 'default' -> 'paper'"):
        bandit_protocol.main([*args, "--method", "paper"])
    # another projection of the default method is another identity too
    with pytest.raises(ValueError, match="fit_options"):
        bandit_protocol.main([*args, "--tube-quantile", "0.0"])
    with pytest.raises(ValueError, match="change the default method, not 'paper'"):
        bandit_protocol.main([*args, "--method", "paper", "--tube-margin", "0.25"])
    with pytest.raises(ValueError, match="change the default method, not 'paper'"):
        bandit_protocol.main([*args, "--method", "paper", "--projection", "hard"])
