"""Rendering: headless backend choice, cameras that show the parts, human mode, keyword checks."""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import gromp_envs
from gromp_envs.core.rendering import write_video
from gromp_envs.experts import make_expert

TASKS = {
    "gromp_envs/PegInsertion-v1": "collar",
    "gromp_envs/NutThreading-v1": "bolt",
    "gromp_envs/USBInsertion-v1": "usb_plug",
    "gromp_envs/BatteryCover-v1": "battery_body",
}
HAS_OSMESA = ctypes.util.find_library("OSMesa") is not None


def _run_child(code: str, env_update: dict[str, str | None]) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(gromp_envs.__file__).resolve().parents[1])
    for k, v in env_update.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


RENDER_ONE = """
import sys, importlib.abc
BLOCK = {blocked!r}

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name in BLOCK:
            raise ImportError(f"{{name}} blocked by the test")
        return None

sys.meta_path.insert(0, Block())
import gymnasium as gym, gromp_envs
from gromp_envs.core.rendering import gl_backend
env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct", render_mode="rgb_array")
env.reset(seed=0)
frame = env.render()
assert frame.shape == (240, 320, 3) and frame.dtype.name == "uint8" and frame.std() > 5
print("BACKEND", gl_backend())
"""


def test_renders_headless_with_mujoco_gl_unset():
    out = _run_child(RENDER_ONE.format(blocked=[]), {"MUJOCO_GL": None, "PYOPENGL_PLATFORM": None})
    assert out.returncode == 0, out.stderr[-3000:]
    assert "BACKEND egl" in out.stdout or "BACKEND osmesa" in out.stdout


def test_falls_back_to_osmesa_or_names_both_backends():
    out = _run_child(
        RENDER_ONE.format(blocked=["mujoco.egl"]), {"MUJOCO_GL": None, "PYOPENGL_PLATFORM": None}
    )
    if HAS_OSMESA:
        assert out.returncode == 0, out.stderr[-3000:]
        assert "BACKEND osmesa" in out.stdout
    else:
        assert out.returncode != 0
        err = out.stderr
        assert "RuntimeError" in err and "egl:" in err and "osmesa:" in err, err[-3000:]
        assert "libegl1" in err and "libosmesa6" in err and "MUJOCO_GL" in err


def test_no_backend_error_names_both():
    out = _run_child(
        RENDER_ONE.format(blocked=["mujoco.egl", "mujoco.osmesa"]),
        {"MUJOCO_GL": None, "PYOPENGL_PLATFORM": None},
    )
    assert out.returncode != 0
    assert "no headless OpenGL backend" in out.stderr
    assert "egl: ImportError" in out.stderr and "osmesa: ImportError" in out.stderr


def test_explicit_mujoco_gl_is_respected():
    out = _run_child(RENDER_ONE.format(blocked=[]), {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": None})
    assert out.returncode == 0, out.stderr[-3000:]
    assert "BACKEND egl" in out.stdout
    if not HAS_OSMESA:  # the user's choice is not silently replaced by another backend
        out = _run_child(
            RENDER_ONE.format(blocked=[]), {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": None}
        )
        # MuJoCo >= 4 lets the import pass and our renderer names the choice; 3.x already
        # refuses at `import mujoco`
        assert out.returncode != 0 and "osmesa" in out.stderr.lower()
        assert "BACKEND" not in out.stdout


@pytest.fixture(scope="module")
def gl_ok():
    if os.environ.get("MUJOCO_GL", "") not in ("egl", "osmesa"):
        pytest.skip("set MUJOCO_GL=egl (or osmesa) to compare with mujoco.Renderer here")


def test_frames_equal_mujoco_renderer(gl_ok):
    env = gym.make("gromp_envs/USBInsertion-v1", tactile="direct", render_mode="rgb_array")
    env.reset(seed=0)
    u = env.unwrapped
    ours = env.render()
    with mujoco.Renderer(u.model, u.render_height, u.render_width) as r:
        r.update_scene(u.data, camera=u.render_camera)
        np.testing.assert_array_equal(ours, r.render())
    env.close()
    env.close()  # closing twice is allowed


def _pixels(renderer, env, body: str) -> float:
    """Fraction of the frame covered by the geoms of ``body`` (segmentation rendering)."""
    u = env.unwrapped
    renderer.update_scene(u.data, camera=u._camera_id())
    seg = renderer.render()
    bid = u.model.body(body).id
    geoms = np.flatnonzero(u.model.geom_bodyid == bid)
    is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
    return float((is_geom & np.isin(seg[..., 0], geoms)).mean())


@pytest.mark.parametrize("env_id", list(TASKS))
def test_default_view_shows_held_and_fixed_part(env_id, gl_ok):
    """In the default camera both parts cover >= 0.5% of the frame, all through an expert demo."""
    env = gym.make(env_id, tactile="direct", render_mode="rgb_array")
    u = env.unwrapped
    with mujoco.Renderer(u.model, u.render_height, u.render_width) as r:
        r.enable_segmentation_rendering()
        # the nut's physics is slow: one start (3: a yaw at which its fixed cameras fail)
        for seed in (3,) if "Nut" in env_id else (0, 3):
            obs, _ = env.reset(seed=seed)
            expert = make_expert(env)
            worst = [_pixels(r, env, "object"), _pixels(r, env, TASKS[env_id])]
            for _ in range(120):
                obs, _, terminated, truncated, _ = env.step(expert.predict(obs)[0])
                worst = np.minimum(
                    worst, [_pixels(r, env, "object"), _pixels(r, env, TASKS[env_id])]
                )
                if terminated or truncated:
                    break
            assert worst[0] > 0.005, f"held part hidden in {u.render_camera} (seed {seed}): {worst}"
            assert worst[1] > 0.005, (
                f"fixed part hidden in {u.render_camera} (seed {seed}): {worst}"
            )
    env.close()


@pytest.mark.parametrize("env_id", list(TASKS))
def test_every_camera_renders_and_cameras_differ(env_id, gl_ok):
    env = gym.make(env_id, tactile="direct", render_mode="rgb_array", render_width=96)
    env.reset(seed=0)
    u = env.unwrapped
    assert {"task_cam", "side_cam", "wrist_cam"} <= set(u.camera_names)
    frames = {}
    for cam in list(u.camera_names) + [-1, 0]:
        u.render_camera = cam
        frames[cam] = env.render()
        assert frames[cam].shape == (240, 96, 3)
    names = list(u.camera_names)
    assert all(not np.array_equal(frames[a], frames[b]) for a in names for b in names if a < b)
    np.testing.assert_array_equal(frames[0], frames[names[0]])  # id 0 is the first camera
    picked = gym.make(env_id, tactile="direct", render_mode="rgb_array", render_camera="side_cam")
    picked.reset(seed=0)
    assert picked.unwrapped.render_camera == "side_cam"
    env.close()
    picked.close()


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"obs_tactile_rgb": "no"}, TypeError, "obs_tactile_rgb must be a bool"),
        ({"dense_reward": 1}, TypeError, "dense_reward must be a bool"),
        ({"render_width": 0}, ValueError, "render_width must be a positive"),
        ({"render_height": -5}, ValueError, "render_height must be a positive"),
        ({"render_width": 64.0}, TypeError, "render_width must be an int"),
        ({"render_width": True}, TypeError, "render_width must be an int"),
        ({"timestep": "0.001"}, TypeError, "timestep must be a real number"),
        ({"control_dt": True}, TypeError, "control_dt must be a real number"),
        ({"grip_force": "10"}, TypeError, "grip_force must be a real number"),
        ({"stiffness_trans": "500"}, TypeError, "stiffness_trans must be a real number"),
        ({"render_camera": "nope"}, ValueError, "task_cam"),
        ({"render_camera": 99}, ValueError, "render_camera id"),
        ({"render_camera": 1.5}, TypeError, "render_camera must be a camera name"),
    ],
)
def test_keywords_are_type_checked(kwargs, error, match):
    with pytest.raises(error, match=match):
        gym.make("gromp_envs/PegInsertion-v1", tactile="direct", **kwargs)


def test_flags_accept_numpy_bools_and_ints():
    env = gym.make(
        "gromp_envs/PegInsertion-v1",
        tactile="direct",
        obs_tactile_rgb=np.bool_(True),
        render_width=np.int64(64),
    )
    assert env.unwrapped.obs_tactile_rgb is True and env.unwrapped.render_width == 64
    env.close()


@pytest.mark.skipif(
    bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")), reason="has a display"
)
def test_human_mode_without_display_is_a_clear_error():
    with pytest.raises(RuntimeError, match="needs a display"):
        gym.make("gromp_envs/PegInsertion-v1", tactile="direct", render_mode="human")
    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct", render_mode="rgb_array")
    assert "human" in type(env.unwrapped).metadata["render_modes"]
    assert env.unwrapped.metadata["render_modes"] == ["rgb_array"]  # what this machine can do
    env.close()


@pytest.mark.skipif(
    not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")), reason="needs a display"
)
def test_human_mode_opens_the_viewer():
    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct", render_mode="human")
    obs, _ = env.reset(seed=0)
    assert env.unwrapped._viewer is not None and env.unwrapped._viewer.is_running()
    env.step(obs["proprio"])
    assert env.render() is None
    env.close()
    assert env.unwrapped._viewer is None


def test_write_video(tmp_path):
    pytest.importorskip("moviepy")
    frames = [np.full((48, 64, 3), 20 * k, dtype=np.uint8) for k in range(6)]
    path = write_video(frames, tmp_path / "sub" / "v.mp4", fps=10)
    assert Path(path).stat().st_size > 500
    with pytest.raises(ValueError, match="uint8"):
        write_video([np.zeros((4, 4, 3))], tmp_path / "bad.mp4")
    with pytest.raises(ValueError, match="at least one"):
        write_video([], tmp_path / "none.mp4")
