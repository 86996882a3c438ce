"""``benchmarks.regime_map``: its statistics, its files and the tables the README quotes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from benchmarks import regime_map

REPO = Path(__file__).resolve().parents[1]
TRIALS = REPO / "benchmarks" / "results" / "regime_trials.csv"


def _rows(rung, setting, outcomes, task="peg", frame=None):
    """Rows of one sweep: ``outcomes`` maps arm -> list of success flags (trial i, seed 100+i)."""
    frame = frame or regime_map.SETTINGS[setting][1]
    rows = []
    for arm, flags in outcomes.items():
        for i, s in enumerate(flags):
            rows.append(
                {
                    "task": task,
                    "replication": 0,
                    "count": 20,
                    "trial": i,
                    "seed": 100 + i,
                    "arm": arm,
                    "success": int(s),
                    "residual_mean": 0.1 * (arm == "dp") + 0.01 * i,
                    "realism": rung,
                    "dp_frame": frame if arm == "dp" else "",
                }
            )
    return rows


def test_summary_pairs_arms_on_their_seeds():
    rows = _rows("lab", "paper", {"dp": [1, 0, 0, 1], "gromp": [1, 1, 0, 0], "hold": [0] * 4})
    s = regime_map.summarise({("lab", "paper"): rows})
    e = s["peg"]["lab"]["paper"]
    assert (e["arms"]["dp"].successes, e["arms"]["dp"].trials) == (2, 4)
    c = e["paired"]["gromp"]
    assert (c.only_a, c.only_b, c.both, c.neither) == (1, 1, 1, 1)
    assert e["dp_residual"] == pytest.approx(0.1 + 0.015)
    assert s["all"]["lab"]["paper"]["arms"]["gromp"].successes == 2
    rows[4]["seed"] = 999  # gromp's first trial on another seed than dp's
    with pytest.raises(ValueError, match="unpaired seeds"):
        regime_map.summarise({("lab", "paper"): rows})


def test_a_sweep_of_another_rung_or_dp_is_refused(tmp_path):
    rows = _rows("lab", "paper", {"dp": [1], "hold": [0]})
    regime_map.check_sweep(rows, "lab", "paper", tmp_path)
    with pytest.raises(ValueError, match="ran at realism 'lab', not 'field'"):
        regime_map.check_sweep(rows, "field", "paper", tmp_path)
    with pytest.raises(ValueError, match="its DP is tool-frame, 'ours' is object"):
        regime_map.check_sweep(rows, "lab", "ours", tmp_path)
    old = [{**r, "realism": ""} for r in _rows("ideal", "paper", {"dp": [1]})]
    regime_map.check_sweep(old, "ideal", "paper", tmp_path)  # before the ladder: ideal


def test_trials_file_round_trip_and_refusal(tmp_path):
    runs = {
        ("lab", "paper"): _rows("lab", "paper", {"dp": [1, 0], "gromp": [1, 1]}),
        ("ideal", "ours"): _rows("ideal", "ours", {"dp": [0, 1], "gromp": [0, 1]}),
    }
    path = tmp_path / "trials.csv"
    regime_map.write_trials(runs, path)
    back = regime_map.read_trials(path)
    rungs, settings = ["ideal", "lab", "field"], ["paper", "ours"]
    assert (
        regime_map.report(back, rungs, settings)[3] == regime_map.report(runs, rungs, settings)[3]
    )
    bad = tmp_path / "bad.csv"
    bad.write_text("task,arm\npeg,dp\n")
    with pytest.raises(ValueError, match="not a regime-map trials file"):
        regime_map.read_trials(bad)


def test_sweep_command_lines_name_the_rung_and_the_dp():
    argv = regime_map.sweep_argv("field", "paper", Path("o"), ["peg"], [20], 20, 2)
    assert argv[argv.index("--realism") + 1] == "field"
    assert "--dp-inhand" in argv and "kinesthetic" in argv and "--workers" in argv
    assert "--dp-inhand" not in regime_map.sweep_argv(
        "lab", "ours", Path("o"), ["peg"], [20], 20, 0
    )


def _committed_map() -> str:
    """The regime-map tables (every rung and setting) the committed per-trial file gives (the
    README blocks themselves are checked through :mod:`benchmarks.doc_blocks`)."""
    from benchmarks import doc_blocks

    return doc_blocks.blocks()["regime-map"][1]()


def test_the_headline_counts_tasks_by_the_sign_of_their_difference():
    """The ahead / level / behind column counts tasks by the sign of the paired difference."""
    rows = []
    for task, gromp in (("peg", [1, 1, 0]), ("nut", [0, 0, 0]), ("usb", [0, 1, 0])):
        rows += _rows("ideal", "paper", {"dp": [0, 1, 0], "gromp": gromp}, task=task)
    summary = regime_map.summarise({("ideal", "paper"): rows})
    table = regime_map.headline_markdown(summary, ["ideal"], ["paper"])
    line = table.splitlines()[2]
    assert "| 1 / 1 / 1 |" in line, line
    assert "3/9" in line and "| paper (tool frame) | ideal |" in line


#: A rate or a paired difference with its 95 % interval, as the tables print them.
_FIGURE = re.compile(r"(?:\d+/\d+|[-+]\d\.\d\d)? ?\[[-+]?\d\.\d\d, [-+]?\d\.\d\d\]")


@pytest.mark.docs
def test_the_front_readme_quotes_figures_of_the_committed_trials():
    """Every rate or paired difference with its interval that README.md's summary ("Where the
    benchmark stands", its realism-ladder bullet included) quotes is a figure of the regime-map
    tables (the 60-trial ones too) or of the default quick sweep's tables (``k/n = rate [lo,
    hi]`` quoted as ``k/n [lo, hi]``) that the committed per-trial files give: a summary left
    behind by a re-run table fails."""
    from benchmarks import doc_blocks

    if not TRIALS.exists():
        pytest.skip("no committed regime-map trials")
    quick = doc_blocks.blocks()["quick-sweep"][1]()
    horizon = doc_blocks.blocks()["horizon-60"][1]()
    generated = "\n".join(
        [_committed_map(), horizon, re.sub(r"(\d+/\d+) = \d\.\d\d", r"\1", quick)]
    )
    text = (REPO / "README.md").read_text()
    summary = text.split("Where the benchmark stands", 1)[1].split("\n## Install", 1)[0]
    quoted = [f.strip() for f in _FIGURE.findall(summary)]
    assert len(quoted) >= 5, quoted
    missing = [f for f in quoted if f not in generated]
    assert not missing, f"README.md quotes figures no committed table gives: {missing}"
    # the check can fail
    assert "61/80 [0.67, 0.85]" not in generated


def _write_results(path: Path, rows: list[dict]) -> None:
    """A sweep's ``results.csv`` with the columns the map reads."""
    import csv

    path.mkdir(parents=True, exist_ok=True)
    from benchmarks.report import _INT_COLUMNS

    extra = {k: 0 for k in _INT_COLUMNS if k not in rows[0]} | {"residual_final": 0.0}
    cols = [*rows[0].keys(), *extra]
    with (path / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({**r, **extra})


def test_a_rerun_sweep_replaces_its_tasks_in_a_trials_file(tmp_path):
    """``--trials-file F --dir RUNG:SETTING=D``: the tasks of D's sweep replace theirs in F,
    every other task and (rung, setting) is kept, and the merged file is written."""
    old = {
        ("lab", "paper"): _rows("lab", "paper", {"dp": [1, 0], "gromp": [1, 1]}, task="peg")
        + _rows("lab", "paper", {"dp": [0, 0], "gromp": [0, 0]}, task="battery"),
        ("ideal", "ours"): _rows("ideal", "ours", {"dp": [0, 1], "gromp": [0, 1]}, task="battery"),
    }
    base = tmp_path / "trials.csv"
    regime_map.write_trials(old, base)
    new_battery = _rows("lab", "paper", {"dp": [1, 1], "gromp": [1, 0]}, task="battery")
    _write_results(tmp_path / "bat-lab-a", new_battery)
    out = tmp_path / "map"
    code = regime_map.main(
        ["--trials-file", str(base), "--dir", f"lab:paper={tmp_path / 'bat-lab-a'}"]
        + ["--out", str(out)]
    )
    assert code == 0
    merged = regime_map.read_trials(out / "regime_trials.csv")
    lab = merged[("lab", "paper")]
    assert [r["task"] for r in lab] == ["peg"] * 4 + ["battery"] * 4
    got = {(r["task"], r["arm"], r["trial"]): r["success"] for r in lab}
    assert got[("battery", "dp", 0)] == 1 and got[("battery", "gromp", 1)] == 0  # the re-run
    assert got[("peg", "dp", 1)] == 0  # kept
    assert len(merged[("ideal", "ours")]) == 4  # untouched
    assert regime_map.merge_tasks([], new_battery) == new_battery


def test_the_60_trial_tables_begin_with_the_20_trial_tables():
    """A cell's seeds and bandit chain do not depend on its number of trials: the first 20
    trials of every (rung, task, arm) chain of the 60-trial sweeps are the committed 20-trial
    rows, seed for seed and outcome for outcome."""
    from collections import Counter

    def by_trial(rows, below=None):
        return {
            (r["task"], r["arm"], int(r["trial"])): (int(r["seed"]), int(r["success"]))
            for r in rows
            if below is None or int(r["trial"]) < below
        }

    long = regime_map.read_trials(TRIALS.with_name("regime_trials_t60.csv"))
    short = regime_map.read_trials(TRIALS)
    assert set(long) == {("ideal", "paper"), ("lab", "paper"), ("ideal", "ours")}
    for key, rows in long.items():
        assert by_trial(rows, below=20) == by_trial(short[key]), key
        counts = Counter((r["task"], r["arm"]) for r in rows)
        assert set(counts.values()) == {60} and len(counts) == 4 * 6, key
