"""``benchmarks.timing_compare``: two sweep runs' stage costs side by side, with ratios."""

from __future__ import annotations

import json

import pytest

from benchmarks import report, timing_compare


def _run(path, jobs, wall, revision=None):
    path.mkdir()
    timing = {"backend": "local:2", "workers": 2, "completed": True, "wall_seconds": wall}
    timing["jobs"] = {k: {"start": s, "end": e, "seconds": e - s} for k, (s, e) in jobs.items()}
    if revision:
        timing["provenance"] = {"revision": revision}
    (path / "timing.json").write_text(json.dumps(timing))
    return path


def test_stages_ratios_groups_and_missing_stages(tmp_path):
    old = _run(
        tmp_path / "old",
        {
            "demos/peg": (0, 10),
            "ihp/peg": (10, 110),
            "train/a": (110, 510),
            "train/b": (110, 510),
            "eval/a/dp": (510, 530),
        },
        wall=600,
    )
    new = _run(
        tmp_path / "new",
        {
            "demos/peg": (0, 10),
            "frames/peg/sessions": (10, 40),
            "frames/peg/expert": (10, 30),
            "ihp/peg": (40, 90),
            "train/a": (90, 290),
            "train/b": (90, 290),
            "eval/a/dp": (290, 300),
            "eval/a/gromp": (300, 330),
        },
        wall=330,
        revision="abc1234",
    )
    jobs = json.loads((new / "timing.json").read_text())["jobs"]
    assert report.timing_stages(jobs)["DP training"] == (2, 400.0, 200.0)
    table = timing_compare.compare_markdown(old, new, ("old", "new"))
    rows = {line.split(" | ")[0].strip("| *"): line for line in table.splitlines()}
    assert rows["DP training"].endswith("| 2 / 800 s / 400 s | 2 / 400 s / 200 s | 0.50 / 0.50 |")
    assert rows["rollouts `gromp`"].startswith("| rollouts `gromp` | - |")
    assert rows["rollouts `gromp`"].endswith("| - |")
    # frames (30 + 20 s) and the estimator (50 s) of the new run against the old estimator job
    together = rows["in-hand data and estimator, together"]
    assert "1 / 100 s / 100 s | 3 / 100 s / 80 s | 1.00 / 0.80" in together
    assert "| 10.0 min | 5.5 min | 0.55 |" in rows["the whole run, wall"]
    assert "new: 2 worker(s) (local:2), code abc1234" in table
    assert "old: 2 worker(s) (local:2), no provenance recorded" in table


def test_a_folder_without_timing_is_named(tmp_path, capsys):
    ok = _run(tmp_path / "ok", {"demos/peg": (0, 1)}, wall=1)
    assert timing_compare.main([str(tmp_path / "missing"), str(ok)]) == 2
    assert "missing: no timing.json" in capsys.readouterr().err
    empty = _run(tmp_path / "empty", {}, wall=1)
    with pytest.raises(ValueError, match="records no finished job"):
        timing_compare.compare_markdown(ok, empty)
