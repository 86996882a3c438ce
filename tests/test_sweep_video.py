"""``gromp-sweep --video``: one rollout video per arm and cell, the same physics as without."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from benchmarks import sweep
from benchmarks.config import profile

pytest.importorskip("moviepy")


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_sweep_writes_one_video_per_arm_and_cell(tmp_path):
    iio = pytest.importorskip("imageio.v3")
    cfg = profile("tiny", tasks=("peg",), arms=("hold", "expert"), demo_counts=(3,), prior_demos=2)
    data = tmp_path / "data"
    with_video = sweep.run_sweep(
        cfg, tmp_path / "v", data_dir=data, workers=1, progress=False, video=True
    )
    plain = sweep.run_sweep(cfg, tmp_path / "p", data_dir=data, workers=1, progress=False)
    rows, rows_plain = _rows(with_video), _rows(plain)
    # rendering changes nothing that is measured
    keep = ("arm", "seed", "success", "steps")
    assert [{k: r[k] for k in keep} for r in rows] == [{k: r[k] for k in keep} for r in rows_plain]
    videos = sorted(p.name for p in (tmp_path / "v" / "videos").glob("*.mp4"))
    cells = {(r["task"], int(r["replication"]), int(r["count"])) for r in rows}
    want = sorted(f"{t}_r{rep}_n{n:03d}-{arm}.mp4" for t, rep, n in cells for arm in cfg.arms)
    assert videos == want
    assert not (tmp_path / "p" / "videos").exists()
    first = {r["arm"]: int(r["steps"]) for r in rows if r["trial"] == "0"}
    clips = {}
    for name in videos:
        frames = iio.imread(tmp_path / "v" / "videos" / name)
        arm = name.rsplit("-", 1)[1][: -len(".mp4")]
        assert frames.shape[1:] == (240, 320, 3) and frames.std() > 5
        assert len(frames) == first[arm] + 1  # the reset frame and one per step
        clips[arm] = frames
    # the expert moves the peg, holding does not
    moved = {arm: np.abs(c[0].astype(int) - c[-1]).mean() for arm, c in clips.items()}
    assert moved["expert"] > 2 * moved["hold"], moved


def test_video_flag_is_on_the_command_line():
    assert "--video" in _help()


def _help() -> str:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit):
        sweep.main(["--help"])
    return buf.getvalue()
