"""The experiment kernel: a study added in three steps, its store, resume and identity check."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401
from benchmarks import study_kernel as sk
from benchmarks.runner import run_episode

PEG = "gromp_envs/PegInsertion-v1"


# ---- step 1: the preset -------------------------------------------------------------------
@dataclass(frozen=True)
class HoldConfig:
    seeds: tuple[int, ...] = (0, 1)
    steps: int = 3
    label: str = "a"


@dataclass(frozen=True)
class HoldUnit:
    seed: int

    def key(self) -> str:
        return f"seed{self.seed}"


# ---- step 2: plan, run_unit, report ---------------------------------------------------------
RUNS: list[int] = []


def plan(config: HoldConfig) -> list[HoldUnit]:
    return [HoldUnit(s) for s in config.seeds]


def run_unit(unit: HoldUnit, config: HoldConfig) -> dict:
    """Hold the hand still for a few steps: the object's height change (a real rollout)."""
    RUNS.append(unit.seed)
    env = gym.make(PEG, tactile="direct")
    try:
        start = {}

        def act(obs, info, first):
            start.setdefault("z", float(info["T_so"][2, 3]))
            return obs["proprio"]

        ep = run_episode(env, act, unit.seed, max_steps=config.steps, judge=True)
        return {
            "success": ep.success,
            "steps": ep.steps,
            "dz_mm": 1e3 * (float(ep.info["T_so"][2, 3]) - start["z"]),
        }
    finally:
        env.close()


def report(config: HoldConfig, rows: list[dict]) -> str:
    k = sum(r["success"] for r in rows)
    return f"hold: {k}/{len(rows)} succeed, max |dz| {max(abs(r['dz_mm']) for r in rows):.3f} mm"


# ---- step 3: register ------------------------------------------------------------------------
HOLD = sk.register_study(
    sk.Study(
        name="test-hold",
        description="holding still succeeds nowhere",
        config_cls=HoldConfig,
        plan=plan,
        run_unit=run_unit,
        report=report,
        identity=lambda c: {"steps": c.steps, "label": c.label},
    )
)


def test_a_study_added_in_three_steps_runs_resumes_and_grows(tmp_path):
    RUNS.clear()
    run = sk.run_study("test-hold", HoldConfig(), tmp_path, log=lambda *a: None)
    assert (run.ran, run.reused) == (2, 0) and RUNS == [0, 1]
    assert [r["key"] for r in run.rows] == ["seed0", "seed1"]
    assert all(r["steps"] == 3 and not r["success"] for r in run.rows)  # the one judge: a failure
    assert all(abs(r["dz_mm"]) < 1.0 for r in run.rows)  # the grasp holds the peg
    assert (tmp_path / "tables.md").read_text().startswith("hold: 0/2 succeed")
    # resume: nothing runs again; a grown grid runs only its new unit
    assert sk.run_study(HOLD, HoldConfig(), tmp_path, log=lambda *a: None).ran == 0
    grown = sk.run_study(HOLD, HoldConfig(seeds=(0, 1, 2)), tmp_path, log=lambda *a: None)
    assert (grown.ran, grown.reused) == (1, 2) and RUNS == [0, 1, 2]
    # a line cut by a kill is run again
    path = tmp_path / "rows.jsonl"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-1] + [lines[-1][:10]]) + "\n")
    again = sk.run_study(HOLD, HoldConfig(seeds=(0, 1, 2)), tmp_path, log=lambda *a: None)
    assert again.ran == 1 and RUNS[-1] == 2
    assert again.rows[2]["dz_mm"] == pytest.approx(grown.rows[2]["dz_mm"], abs=0)  # seeded


def test_another_identity_is_refused_by_name(tmp_path):
    sk.run_study(HOLD, HoldConfig(seeds=(0,)), tmp_path, log=lambda *a: None)
    with pytest.raises(ValueError, match=r"steps: 3 -> 4"):
        sk.run_study(HOLD, HoldConfig(seeds=(0,), steps=4), tmp_path, log=lambda *a: None)
    with pytest.raises(ValueError, match="simulator changed .*physics peg: 'x' -> 'y'"):
        sk.check_identity(tmp_path / "m", {"physics": {"peg": "x"}}, merge=("physics",))
        sk.check_identity(tmp_path / "m", {"physics": {"peg": "y"}}, merge=("physics",))
    # a merged entry may grow
    got = sk.check_identity(tmp_path / "m", {"physics": {"nut": "z"}}, merge=("physics",))
    assert got["physics"] == {"peg": "x", "nut": "z"}


def test_identity_check_exact_ignored_and_corrupt_records(tmp_path):
    """The options the sweep's config.json and data.json use: every entry compared, nested
    changes named by path, ignored keys recorded but not compared, records of other keys kept,
    and a corrupt record named."""
    out = tmp_path / "o"
    sk.check_identity(out, {"a": 1, "cfg": {"seed": 0, "arms": ["dp"]}}, file="c.json", exact=True)
    with pytest.raises(ValueError, match=r"another configuration \(cfg\.seed: 0 -> 1\)"):
        sk.check_identity(
            out,
            {"a": 1, "cfg": {"seed": 1, "arms": ["dp"]}},
            file="c.json",
            exact=True,
            what="another configuration",
        )
    with pytest.raises(ValueError, match=r"a: 1 -> None"):  # a missing entry is a change
        sk.check_identity(out, {"cfg": {"seed": 0, "arms": ["dp"]}}, file="c.json", exact=True)
    # without exact, an entry only one record has is neither compared nor lost
    sk.check_identity(out, {"b": 2}, file="c.json")
    assert json.loads((out / "c.json").read_text())["a"] == 1
    # a merged record: paths ignored (the first one kept), other fields compared, tasks added
    rec = {"digest": "d0", "path": "/x"}
    sk.check_identity(out, {"peg": {"demos": rec}}, merge=("peg",), ignore=("path",), file="d.json")
    moved = {"digest": "d0", "path": "/y"}
    sk.check_identity(
        out, {"peg": {"demos": moved}}, merge=("peg",), ignore=("path",), file="d.json"
    )
    sk.check_identity(out, {"nut": {"demos": rec}}, merge=("nut",), ignore=("path",), file="d.json")
    data = json.loads((out / "d.json").read_text())
    assert data == {"peg": {"demos": rec}, "nut": {"demos": rec}}
    with pytest.raises(ValueError, match=r"the demos of 'peg' .*peg demos\.digest: 'd0' -> 'd1'"):
        sk.check_identity(
            out,
            {"peg": {"demos": {"digest": "d1", "path": "/x"}}},
            merge=("peg",),
            ignore=("path",),
            file="d.json",
            merge_what="the {key} of {name!r} differ",
        )
    (out / "c.json").write_text("{ cut")
    with pytest.raises(ValueError, match=r"c\.json: corrupt identity record"):
        sk.check_identity(out, {"a": 1}, file="c.json")


def test_registry_refusals():
    with pytest.raises(KeyError, match="unknown study 'nope'; registered: .*experts"):
        sk.get_study("nope")
    with pytest.raises(ValueError, match="already registered"):
        sk.register_study(sk.Study("test-hold", "", HoldConfig, plan, run_unit, report))
    with pytest.raises(TypeError, match="takes a HoldConfig, got dict"):
        sk.run_study(HOLD, {}, "unused")
    store = sk.ResultStore(__import__("pathlib").Path("/nonexistent/never/rows.jsonl"))
    assert store.rows == {}


def test_the_expert_study_is_the_expert_table(tmp_path):
    """The registered ``experts`` study gives what ``evaluate_expert`` gives, on the same seeds."""
    from benchmarks.experts import ExpertStudyConfig, evaluate_expert

    config = ExpertStudyConfig(tasks=("peg",), styles=("clean",), episodes=2, tactile="direct")
    run = sk.run_study("experts", config, tmp_path, log=lambda *a: None)
    ref = evaluate_expert("peg", 2, 0, "clean", tactile="direct")
    assert [r["success"] for r in run.rows] == [True, True]
    assert np.mean([r["steps"] for r in run.rows]) == pytest.approx(ref.mean_length)
    assert ref.success_rate == 1.0
    ident = json.loads((tmp_path / "identity.json").read_text())
    assert ident["study"] == "experts" and "peg" in ident["physics"]
    # the folder may gain a task: the peg rows are kept, the USB rows added
    logged = []
    wider = dataclasses.replace(config, tasks=("peg", "usb"))
    run = sk.run_study("experts", wider, tmp_path, log=logged.append)
    assert "2 done, 2 to run" in logged[0]
    assert [r["key"].split("/")[0] for r in run.rows] == ["peg", "peg", "usb", "usb"]
    assert set(json.loads((tmp_path / "identity.json").read_text())["physics"]) == {"peg", "usb"}
    with pytest.raises(ValueError, match="unknown task 'pig'"):
        ExpertStudyConfig(tasks=("pig",))


def test_the_command_line_lists_and_refuses(capsys, tmp_path):
    from benchmarks import study

    assert study.main(["--list"]) == 0
    assert "experts" in capsys.readouterr().out
    assert study.main(["nope", "--out", str(tmp_path)]) == 2
    assert "unknown study 'nope'" in capsys.readouterr().err
    code = study.main(
        ["experts", "--out", str(tmp_path / "e"), "--set", 'tasks=["peg"]']
        + ["--set", 'styles=["clean"]', "--set", "episodes=1", "--set", "tactile=direct"]
    )
    assert code == 0
    assert "peg      clean" in capsys.readouterr().out


def test_the_study_command_refuses_a_file_out_bad_workers_and_lists_fields(capsys, tmp_path):
    from benchmarks import study

    f = tmp_path / "f.txt"
    f.write_text("x")
    assert study.main(["experts", "--out", str(f)]) == 2
    assert f"{f} exists and is not a folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        study.main(["experts", "--out", str(tmp_path / "o"), "--workers", "0"])
    assert "--workers: must be >= 1, got 0" in capsys.readouterr().err
    assert study.main(["experts", "--out", str(tmp_path / "o"), "--set", "tasks=peg"]) == 2
    assert "--set tasks: expected a JSON list" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert study.main(["--list"]) == 0
    assert "--set fields: tasks=('peg'," in capsys.readouterr().out


def _types_unit(unit: HoldUnit, config: HoldConfig) -> dict:
    return {"seeds": type(config.seeds).__name__, "same": config == HoldConfig(seeds=(0, 1, 2))}


TYPES = sk.register_study(
    sk.Study(
        name="test-types",
        description="what run_unit is handed",
        config_cls=HoldConfig,
        plan=plan,
        run_unit=_types_unit,
        report=lambda config, rows: f"{len(rows)} rows",
        unit_from_dict=lambda d: HoldUnit(int(d["seed"])),
    )
)


def test_workers_hand_run_unit_the_config_itself(tmp_path):
    """On worker processes run_unit gets the same frozen config as in the driver (tuples stay
    tuples, it compares equal), and a study registered by the caller's own module runs there."""
    config = HoldConfig(seeds=(0, 1, 2))
    inline = sk.run_study(TYPES, config, tmp_path / "a", log=lambda *a: None)
    spread = sk.run_study(TYPES, config, tmp_path / "b", workers=2, log=lambda *a: None)
    assert [r["seeds"] for r in spread.rows] == [r["seeds"] for r in inline.rows] == ["tuple"] * 3
    assert all(r["same"] for r in spread.rows)


def test_the_study_command_imports_a_module_that_registers_a_study(capsys, tmp_path, monkeypatch):
    from benchmarks import study

    (tmp_path / "my_probe_studies.py").write_text(
        "from benchmarks import study_kernel as sk\n"
        "from tests.test_study_kernel import HoldConfig, plan, _types_unit\n"
        "sk.register_study(sk.Study('probe-mine', 'mine', HoldConfig, plan, _types_unit,\n"
        "                           lambda config, rows: f'{len(rows)} mine'))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    out = str(tmp_path / "o")
    assert study.main(["probe-mine", "--out", out]) == 2  # not registered without the import
    assert "unknown study 'probe-mine'" in capsys.readouterr().err
    argv = ["probe-mine", "--out", out, "--set", "seeds=[4]", "--import", "my_probe_studies"]
    assert study.main(argv) == 0
    assert "1 mine" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        study.main(["probe-mine", "--out", out, "--import", "no_such_module_here"])
    assert "--import no_such_module_here" in capsys.readouterr().err
    sk.STUDIES.pop("probe-mine", None)
