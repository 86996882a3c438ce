"""The fixed-reference Lucas-Kanade flow (``flow_preset="lk"``) against independent references."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from scipy import ndimage

import gromp_envs  # noqa: F401
from gromp_envs.tactile.flow import ShearFlow
from gromp_envs.tactile.flow_lk import FixedReferenceFlow, patch_starts
from gromp_envs.tactile.gel import GRID_COLS, GRID_ROWS
from gromp_envs.tactile.render import GelRenderer


def _texture(shape=(52, 72), seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = ndimage.gaussian_filter(rng.random((shape[0] + 16, shape[1] + 16)), 1.5)
    img = (img - img.min()) / np.ptp(img)
    return img


def _u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(40 + 175 * img), 0, 255).astype(np.uint8)


def _crop(img: np.ndarray, shape=(52, 72)) -> np.ndarray:
    return img[8 : 8 + shape[0], 8 : 8 + shape[1]]


@pytest.mark.parametrize("shift", [(0.3, -0.2), (-0.7, 0.45), (1.6, 0.9)])
def test_recovers_a_translation_made_by_scipy(shift):
    dx, dy = shift
    tex = _texture()
    ref = _u8(_crop(tex))
    # the content moves by (dx, dy): I_t(x) = I_0(x - d)
    moved = _u8(_crop(ndimage.shift(tex, (dy, dx), order=3, mode="nearest")))
    flow = FixedReferenceFlow(ref).calc(moved)
    assert flow.shape == (52, 72, 2) and flow.dtype == np.float32
    inner = flow[8:-8, 8:-8].reshape(-1, 2)
    np.testing.assert_allclose(np.median(inner, axis=0), [dx, dy], atol=0.05)


def test_reference_and_a_uniform_brightness_change_give_no_flow():
    ref = _u8(_crop(_texture()))
    f = FixedReferenceFlow(ref)
    assert np.abs(f.calc(ref)).max() < 1e-3
    brighter = np.clip(ref.astype(np.int16) + 25, 0, 255).astype(np.uint8)
    assert np.abs(f.calc(brighter)[8:-8, 8:-8]).max() < 0.05  # the patches are mean-normalised


def test_a_frame_smaller_than_the_patch_at_a_coarse_level_is_still_covered():
    tex = _texture((12, 40))
    ref = _u8(_crop(tex, (12, 40)))
    moved = _u8(_crop(ndimage.shift(tex, (0.0, 0.4), order=3, mode="nearest"), (12, 40)))
    flow = FixedReferenceFlow(ref, levels=2, patch=8).calc(moved)  # coarse level: 6 x 20
    assert np.all(flow[..., 0] != 0.0)  # every pixel got a patch
    np.testing.assert_allclose(np.median(flow[2:-2, 4:-4, 0]), 0.4, atol=0.1)


def test_patches_cover_the_frame_flush_with_both_borders():
    for size, patch, stride in [(52, 8, 8), (72, 8, 6), (13, 8, 8), (8, 8, 8), (5, 8, 8)]:
        s = patch_starts(size, patch, stride)
        assert s[0] == 0 and (size <= patch or s[-1] == size - patch)
        assert np.all(np.diff(s) <= stride) and np.all(np.diff(s) > 0)


def test_more_accurate_than_dis_on_a_rendered_gel_twist():
    """A rotational shear field, rendered by the gel renderer at the sensor's 2 x 2 binning,
    read back by both flows and compared with the field that made it."""
    r = GelRenderer(seed=0)
    rows, cols = np.mgrid[0:GRID_ROWS, 0:GRID_COLS].astype(float)
    cy, cx = (GRID_ROWS - 1) / 2, (GRID_COLS - 1) / 2
    field = np.zeros((GRID_ROWS, GRID_COLS, 2))
    field[..., 0], field[..., 1] = -0.03 * (rows - cy), 0.03 * (cols - cx)  # mm, a small twist
    pressure = np.full((GRID_ROWS, GRID_COLS), 20.0)
    rest = (np.zeros_like(field), np.zeros_like(pressure))
    ref = r.render_gray(*rest, 2)
    gray = r.render_gray(field, pressure, 2)
    err = {}
    for preset in ("gelslim", "lk"):
        shear = ShearFlow(ref, preset, binning=2).shear(gray)
        err[preset] = float(np.sqrt(np.mean((shear[1:-1, 1:-1] - field[1:-1, 1:-1]) ** 2)))
    assert err["lk"] < err["gelslim"]
    assert err["lk"] < 0.3 * np.abs(field).mean() + 0.01


def test_shear_flow_lk_pickles_and_refuses_bad_input():
    ref = _u8(_crop(_texture((104, 144)), (104, 144)))
    est = ShearFlow(ref, "lk")
    moved = np.roll(ref, 1, axis=1)
    again = pickle.loads(pickle.dumps(est))
    np.testing.assert_array_equal(again.shear(moved), est.shear(moved))
    with pytest.raises(ValueError, match="unknown flow preset 'turbo'.*'lk'"):
        ShearFlow(ref, "turbo")
    f = FixedReferenceFlow(ref)
    with pytest.raises(ValueError, match="reference's shape"):
        f.calc(ref[:-8])
    with pytest.raises(ValueError, match="uint8"):
        f.calc(ref.astype(np.float32))
    with pytest.raises(ValueError, match="levels must be an integer >= 1"):
        FixedReferenceFlow(ref, levels=0)
    with pytest.raises(ValueError, match="too small"):
        FixedReferenceFlow(np.zeros((6, 6), np.uint8), levels=3)


def test_env_flow_preset_reads_the_gel_as_dis_does_on_an_expert_episode():
    """The same seeded nut episode (the largest gel displacements) with DIS, with ``lk`` and in
    direct mode: the physics is the same (the flow only observes), and ``lk``'s shear follows
    the gel's displacement more closely than DIS's."""
    from gromp_envs.experts import make_expert

    fields = {}
    for preset in ("gelslim", "lk", None):
        kw = {"tactile": "direct"} if preset is None else {"flow_preset": preset}
        env = gym.make("gromp_envs/NutThreading-v1", **kw)
        expert = make_expert(env)
        obs, _ = env.reset(seed=0)
        expert.reset(seed=0)
        shear, poses = [], []
        for _ in range(60):
            obs, *_ = env.step(expert.predict(obs)[0])
            shear.append(obs["shear"].copy())
            poses.append(obs["proprio"].copy())
        fields[preset] = (np.array(shear), np.array(poses), env.unwrapped.physics_digest)
        env.close()
    np.testing.assert_array_equal(fields["lk"][1], fields["gelslim"][1])
    np.testing.assert_array_equal(fields["lk"][1], fields[None][1])
    assert fields["lk"][2] != fields["gelslim"][2]  # recorded data tell the two apart
    truth = fields[None][0]
    assert np.abs(truth).max() > 0.01  # the episode loads the gels
    err = {p: float(np.sqrt(np.mean((fields[p][0] - truth) ** 2))) for p in ("gelslim", "lk")}
    corr = {p: float(np.corrcoef(fields[p][0].ravel(), truth.ravel())[0, 1]) for p in err}
    # nut, seed 0: DIS 0.060 mm RMS, correlation 0.88; lk 0.056 mm, 0.89
    assert err["lk"] < err["gelslim"] and corr["lk"] > corr["gelslim"]
    assert corr["lk"] > 0.8
    with pytest.raises(ValueError, match="flow_preset must be one of .*'lk'.*got 'bogus'"):
        gym.make("gromp_envs/PegInsertion-v1", flow_preset="bogus")
