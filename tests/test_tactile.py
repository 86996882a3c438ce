"""The TactileSensor facade on the two-pad test scene (assets/tactile_test/two_pads.xml).

The scene's world frame is the tool frame: fingers close along x, z points along the fingers.
Left gel: u = -y, v = +z; right gel: u = +y, v = +z (shear channels x_L, y_L, x_R, y_R). The
held box is a free body; the tests load it with a force / torque and check the gel against the
load MuJoCo's contacts carry.
"""

import copy
import pickle

import cv2
import mujoco
import numpy as np
import pytest

from gromp_envs.tactile import GelParams, TactileSensor
from gromp_envs.tactile.contacts import PadContacts
from gromp_envs.tactile.gel import (
    CELL_AREA_MM2,
    GRID_COLS,
    GRID_ROWS,
    gel_displacement,
    spread_field,
)
from gromp_envs.tactile.scene import TEST_SCENE_PATH, PressScene, load_test_model
from tests.reference.tactile import ReferenceRaster, reference_read_pad_contacts, slip_limit

#: Interior cells of the 16 x 12 mm contact patch of the test box (rows 4..8, cols 5..12).
PATCH = (slice(4, 9), slice(5, 13))
#: Newtons carried per mm of displacement of one cell: k * cell area.
K = GelParams().shear_stiffness_kpa_per_mm
N_PER_MM = K * CELL_AREA_MM2 * 1e-3


def _pressed(object_type: str = "box", grip: float = 10.0) -> PressScene:
    scene = PressScene(object_type=object_type, grip_force=grip)
    scene.step(30)
    return scene


def _curl(fx: np.ndarray, fy: np.ndarray) -> float:
    """Mean curl d fy / d u - d fx / d v over the patch interior."""
    c = np.gradient(fy, axis=1) - np.gradient(fx, axis=0)
    return float(c[PATCH].mean())


def _drive(scene, sensors, loads, steps: int = 1):
    """Apply each ``(fy, fz, tx)`` load for ``steps`` control steps; the shear after each."""
    out = []
    for fy, fz, tx in loads:
        scene.push(fy, fz, tx)
        scene.step(steps)
        for s in sensors:
            s.update(scene.data)
        out.append([s.shear for s in sensors])
    return np.array(out)  # (T, n_sensors, 4, 13, 18)


def _carried(field: np.ndarray) -> np.ndarray:
    """Tangential force (N) the gel's traction carries, per channel ``[u_L, v_L, u_R, v_R]``."""
    return N_PER_MM * field.reshape(4, -1).sum(axis=1)


@pytest.mark.parametrize("mode", ["direct", "flow"])
def test_outputs_shapes_and_dtypes(mode):
    scene = _pressed()
    s = TactileSensor(scene.model, mode=mode)
    s.reset(scene.data)
    s.update(scene.data)
    assert s.shear.shape == (4, 13, 18) and s.shear.dtype == np.float32
    assert s.displacement.shape == (4, 13, 18) and s.displacement.dtype == np.float32
    assert s.pressure.shape == (2, 13, 18) and s.pressure.dtype == np.float32
    img = s.images()
    assert img.shape == (2, 104, 144, 3) and img.dtype == np.uint8
    assert s.reference_images().shape == (2, 104, 144, 3)
    np.testing.assert_allclose(s.normal_force, [10.0, 10.0], rtol=1e-3)
    # Pressure: the 10 N spread over the 16 x 12 mm face (~52 kPa), none outside.
    assert 35.0 < float(s.pressure[0][PATCH].mean()) < 60.0
    assert s.pressure[:, 0].max() == 0.0 and s.pressure[:, :, 0].max() == 0.0


def test_constructor_and_call_order_errors():
    model = load_test_model()
    data = mujoco.MjData(model)
    with pytest.raises(ValueError, match="mode"):
        TactileSensor(model, mode="image")
    with pytest.raises(ValueError, match="site"):
        TactileSensor(model, sites=("left_gel", "nope"))
    with pytest.raises(ValueError, match="geom"):
        TactileSensor(model, pads=("nope", "right_pad"))
    with pytest.raises(TypeError):
        TactileSensor(data)
    with pytest.raises(TypeError):
        TactileSensor(model, params={"friction": 1.0})
    s = TactileSensor(model, mode="direct")
    with pytest.raises(RuntimeError, match="reset"):
        s.update(data)
    with pytest.raises(RuntimeError, match="reset"):
        s.images()
    with pytest.raises(TypeError):
        s.reset(model)


def test_no_contact_gives_zero_field():
    scene = PressScene(grip_force=-5.0)  # gripper held open
    direct = TactileSensor(scene.model, mode="direct")
    flow = TactileSensor(scene.model, mode="flow")
    for s in (direct, flow):
        s.reset(scene.data)
    shear = _drive(scene, (direct, flow), [(0.1 * k, 0.05 * k, 0.0) for k in range(5)])
    assert np.all(shear[:, 0] == 0.0)
    assert np.all(direct.pressure == 0.0) and np.all(direct.normal_force == 0.0)
    assert np.all(direct.tangential_load == 0.0)
    assert np.abs(shear[:, 1]).max() < 0.02
    np.testing.assert_array_equal(flow.images(), flow.reference_images())


@pytest.mark.parametrize("mode", ["direct", "flow"])
def test_tangential_load_gives_uniform_field_of_the_gel_stiffness(mode):
    scene = _pressed()
    s = TactileSensor(scene.model, mode=mode)
    s.reset(scene.data)
    # 6 N along tool +y, below the 2 mu F = 20 N slip load: the box sticks (u_L = -y, u_R = +y)
    shear = _drive(scene, [s], [(6.0, 0.0, 0.0)] * 3)[-1, 0]
    assert np.abs(scene.object_offset()[:2]).max() < 1e-5  # sticking, no creep
    load = s.tangential_load
    np.testing.assert_allclose(load[:, 0], [-3.0, 3.0], rtol=1e-3)  # each pad carries half
    tol = 0.2 if mode == "flow" else 0.02
    carried = _carried(shear)
    np.testing.assert_allclose(carried[[0, 2]], [-3.0, 3.0], rtol=tol)
    assert np.abs(carried[[1, 3]]).max() < 0.2
    xl, yl, xr, yr = (ch[PATCH] for ch in shear)
    # about F / (k A) over the 16 x 12 mm face (less: the gel around the face shares the load)
    rigid = 3.0 / (K * 1e-3 * 16.0 * 12.0)
    assert 0.5 * rigid < xr.mean() < rigid and 0.5 * rigid < -xl.mean() < rigid
    assert xl.std() < 0.25 * abs(xl.mean()) and xr.std() < 0.25 * abs(xr.mean())
    assert abs(yl.mean()) < 0.02 and abs(yr.mean()) < 0.02
    # along tool +z: v = +z on both gels; twice the load, twice the carried traction (the
    # field itself grows a little faster: the weakly pressed rim slips first)
    shear_z = [_drive(scene, [s], [(0.0, f, 0.0)] * 2)[-1, 0] for f in (2.0, 4.0)]
    for sh, f in zip(shear_z, (2.0, 4.0)):
        assert sh[1][PATCH].mean() > 0.02 and sh[3][PATCH].mean() > 0.02
        np.testing.assert_allclose(_carried(sh)[[1, 3]], f / 2, rtol=tol)
    ratio = shear_z[1][3][PATCH].mean() / shear_z[0][3][PATCH].mean()
    assert 1.8 < ratio < 2.5


@pytest.mark.parametrize("mode", ["direct", "flow"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_torque_gives_curl_following_the_rotation(mode, sign):
    scene = _pressed()
    s = TactileSensor(scene.model, mode=mode)
    s.reset(scene.data)
    # Torque about tool +x: +x is the right gel's normal and minus the left gel's.
    shear = _drive(scene, [s], [(0.0, 0.0, sign * 0.03)] * 3)[-1, 0]
    assert abs(scene.object_offset()[2]) < 1e-4  # held: no spin
    curl_l, curl_r = _curl(shear[0], shear[1]), _curl(shear[2], shear[3])
    assert sign * curl_r > 0.01 and sign * curl_l < -0.01
    assert curl_r == pytest.approx(-curl_l, rel=0.3)
    # Twist about the patch centre: no net translation.
    assert abs(shear[0][PATCH].mean()) < 0.02 and abs(shear[3][PATCH].mean()) < 0.02
    assert s.tangential_load[1, 2] == pytest.approx(sign * 15.0, rel=0.02)  # N mm, half each


def test_load_unload_cycle_springs_back():
    """Load to the slip limit and beyond (the box slides), then unload: the field follows the
    load and returns to zero, it does not remember the slip."""
    scene = _pressed()
    s = TactileSensor(scene.model, mode="direct")
    s.reset(scene.data)
    peaks = []
    for fz in (4.0, 10.0, 16.0, 19.0):
        shear = _drive(scene, [s], [(0.0, fz, 0.0)] * 2)[-1, 0]
        peaks.append(float(shear[1][PATCH].mean()))
    assert np.all(np.diff(peaks) > 0)
    z_before = scene.object_offset()[1]
    shear = _drive(scene, [s], [(0.0, 21.0, 0.0)])[-1, 0]  # beyond 2 mu F: it slides
    assert scene.object_offset()[1] - z_before > 2e-4
    limit = slip_limit(s.pressure, 1.0, K, GelParams().max_displacement_mm, 1e-3)
    cells = np.hypot(s._state[..., 0], s._state[..., 1])
    np.testing.assert_allclose(cells[limit > 0], limit[limit > 0], rtol=1e-6)  # saturated
    assert np.all(np.hypot(shear[0::2], shear[1::2]) <= limit.max() + 1e-6)
    shear = _drive(scene, [s], [(0.0, 0.0, 0.0)] * 2)[-1, 0]  # unload: still held
    np.testing.assert_allclose(s.normal_force, 10.0, rtol=0.01)
    assert np.abs(shear).max() < 0.05
    scene.grip(-5.0)  # release: exactly zero
    shear = _drive(scene, [s], [(0.0, 0.0, 0.0)] * 10)[-1, 0]
    assert np.all(shear == 0.0)


def test_flow_and_direct_agree_over_press_twist_push():
    scene = PressScene(grip_force=0.0)
    scene.step(5)
    direct = TactileSensor(scene.model, mode="direct")
    flow = TactileSensor(scene.model, mode="flow")
    for s in (direct, flow):
        s.reset(scene.data)
    loads = []
    for k in range(6):  # press
        scene.grip(2.0 * k)
        _drive(scene, (direct, flow), [(0.0, 0.0, 0.0)])
    loads += [(0.0, 0.0, 0.01 * k) for k in range(1, 6)]  # twist
    loads += [(2.0 * k, -1.2 * k, 0.05) for k in range(1, 8)]  # push
    loads += [(14.0 - 2.0 * k, -8.4 + 1.2 * k, 0.05 - 0.01 * k) for k in range(1, 8)]  # back
    shear = _drive(scene, (direct, flow), loads)
    a, b = shear[:, 0].ravel(), shear[:, 1].ravel()
    assert np.abs(a).max() > 0.3  # the sequence does deform the gel
    assert np.corrcoef(a, b)[0, 1] >= 0.9
    assert 0.8 < float(a @ b / (a @ a)) < 1.25  # same magnitude


def test_friction_override_and_stiffness_scale_the_field():
    scene = _pressed()
    sensors = [
        TactileSensor(scene.model, mode="direct", params=GelParams(friction=0.0)),
        TactileSensor(scene.model, mode="direct"),
        TactileSensor(scene.model, mode="direct", params=GelParams(shear_stiffness_kpa_per_mm=200)),
    ]
    for s in sensors:
        s.reset(scene.data)
    shear = _drive(scene, sensors, [(8.0, 0.0, 0.0)] * 2)[-1]
    assert np.all(shear[0] == 0.0)  # frictionless gel: it cannot carry a tangential load
    soft, stiff = np.abs(shear[1][0][PATCH]).mean(), np.abs(shear[2][0][PATCH]).mean()
    assert stiff == pytest.approx(soft / 4, rel=0.02)  # the same load, four times stiffer


def test_images_deterministic_and_pressure_dependent():
    scene = _pressed()
    a = TactileSensor(scene.model, mode="direct", render_images=True)
    b = TactileSensor(scene.model, mode="direct")  # lazy rendering
    for s in (a, b):
        s.reset(scene.data)
    _drive(scene, (a, b), [(3.0, 0.0, 0.01)])
    np.testing.assert_array_equal(a.images(), b.images())
    diff = np.abs(a.images().astype(int) - a.reference_images().astype(int)).sum(axis=-1)
    assert diff[:, 40:64, 50:94].mean() > 20  # the loaded patch is lit
    assert diff[:, :8, :8].max() == 0  # far from the contact nothing changes
    # A different texture seed gives different images of the same state.
    c = TactileSensor(scene.model, mode="direct", texture_seed=5)
    c.reset(scene.data)
    assert np.abs(c.images().astype(int) - a.images().astype(int)).mean() > 5


def test_the_field_is_a_function_of_the_current_load():
    """No hidden memory: a sensor that lived through a load history reads the same as one
    reset on the final state."""
    scene = _pressed()
    s = TactileSensor(scene.model, mode="direct")
    s.reset(scene.data)
    _drive(scene, [s], [(6.0, -3.0, 0.02), (12.0, 2.0, -0.04), (2.0, 1.0, 0.01)])
    fresh = TactileSensor(scene.model, mode="direct")
    fresh.reset(scene.data)
    assert np.abs(s.shear).max() > 0.05
    np.testing.assert_array_equal(s.shear, fresh.shear)
    np.testing.assert_array_equal(s.pressure, fresh.pressure)


def test_line_contact_of_a_capsule():
    scene = _pressed("capsule")
    s = TactileSensor(scene.model, mode="direct")
    s.reset(scene.data)
    p = s.pressure[0]
    cols = p.sum(axis=0)
    assert cols[7:11].sum() > 0.9 * cols.sum()  # a line along v (tool z) at u = 0
    assert (p.sum(axis=1) > 0).sum() >= 7  # extended along v
    np.testing.assert_allclose(s.normal_force, 10.0, rtol=1e-2)
    shear = _drive(scene, [s], [(0.0, 3.0, 0.0)] * 2)[-1, 0]
    np.testing.assert_allclose(_carried(shear)[[1, 3]], 1.5, rtol=0.05)


def _two_boxes_model() -> mujoco.MjModel:
    """Two 8 mm wide free boxes side by side (the second at tool y = -6 mm)."""
    spec = mujoco.MjSpec.from_file(str(TEST_SCENE_PATH))
    spec.geom("object_geom").size = (0.008, 0.004, 0.006)
    other = spec.worldbody.add_body(name="other", pos=(0.0, -0.006, 0.0))
    other.add_freejoint()
    other.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.008, 0.004, 0.006), mass=0.02)
    return spec.compile()


def test_two_bodies_on_one_pad_each_load_their_own_cells():
    scene = PressScene(model=_two_boxes_model())
    scene.set_object(y=0.006)
    scene.step(30)
    s = TactileSensor(scene.model, mode="direct")
    s.reset(scene.data)
    np.testing.assert_allclose(s.normal_force, 10.0, rtol=1e-3)
    shear = _drive(scene, [s], [(0.0, 4.0, 0.0)] * 2)[-1, 0]  # push only the box at y = +6 mm
    # Left gel: u = -y, so the pushed box (y = +6 mm) sits at u = -6 mm (cols 3..7).
    yl = shear[1]
    assert yl[4:9, 3:7].mean() > 0.05
    assert np.abs(yl[4:9, 11:15]).max() < 0.2 * yl[4:9, 3:7].mean()
    # Right gel: u = +y, the pushed box at u = +6 mm.
    yr = shear[3]
    assert yr[4:9, 11:15].mean() > 0.05 and np.abs(yr[4:9, 3:7]).max() < 0.2 * yr[4:9, 11:15].mean()
    np.testing.assert_allclose(_carried(shear)[[1, 3]], 2.0, rtol=0.1)


@pytest.mark.parametrize("mode", ["direct", "flow"])
def test_pickle_and_deepcopy_continue_identically(mode):
    scene = _pressed()
    s = TactileSensor(scene.model, mode=mode)
    s.reset(scene.data)
    _drive(scene, [s], [(3.0, 0.0, 0.01)])
    clones = [pickle.loads(pickle.dumps(s)), copy.deepcopy(s)]
    shear = _drive(scene, [s, *clones], [(5.0, 2.0, 0.02), (8.0, 0.0, 0.03)])
    for c in range(1, 3):
        np.testing.assert_array_equal(shear[:, c], shear[:, 0])
        np.testing.assert_array_equal(clones[c - 1].images(), s.images())


def test_flow_shear_does_not_depend_on_rgb_rendering():
    scene = _pressed()
    a = TactileSensor(scene.model, mode="flow")
    b = TactileSensor(scene.model, mode="flow", render_images=True)
    for s in (a, b):
        s.reset(scene.data)
    shear = _drive(scene, (a, b), [(3.0 * k, 0.0, 0.01 * k) for k in range(1, 4)])
    np.testing.assert_array_equal(shear[:, 0], shear[:, 1])
    np.testing.assert_array_equal(a.images(), b.images())


class _ReferenceSensor(TactileSensor):
    """The sensor in plain numpy (pad-by-pad contact reading with ``mj_contactForce``, the
    original rasteriser, :func:`gel_displacement` per body region), to check the compiled update
    against."""

    def __init__(self, model, mode="direct", **kw):
        super().__init__(model, mode, **kw)
        self._raster = ReferenceRaster(self.params.pressure_sigma_mm)

    def _add_patches(self, layer, c):
        if c.count:
            self._raster.add_patches(layer, c.uv_mm, c.normal_force, c.geom)

    @staticmethod
    def _wrench(c, sel):
        f = c.tangential_force[sel]
        torque = c.uv_mm[sel, 0] * f[:, 1] - c.uv_mm[sel, 1] * f[:, 0] + c.torsion[sel]
        return f.sum(axis=0), float(torque.sum()), float(c.normal_force[sel].sum())

    def _measure(self, data):
        p = self.params
        contacts = reference_read_pad_contacts(self.model, data, self._pad_ids, self._site_ids)
        self._state[:] = 0.0
        if contacts[0].count == 0 and contacts[1].count == 0:
            for a in (self._field, self._pressure, self._normal_force, self._load):
                a[:] = 0.0
            self._no_contact()
            return
        canvas = self._raster.new_canvas(2)
        regions = []  # (pad, cell mask, force, torque, visible fraction)
        bodies = [np.unique(c.body) for c in contacts]
        per_body = [None, None]
        for k, c in enumerate(contacts):
            if bodies[k].size == 1:
                self._add_patches(canvas[k], c)
            elif bodies[k].size > 1:
                layers = self._raster.new_canvas(bodies[k].size)
                for j, b in enumerate(bodies[k]):
                    sel = c.body == b
                    sub = [a[sel] for a in (c.uv_mm, c.normal_mm, c.normal_force)]
                    self._add_patches(
                        layers[j],
                        PadContacts(*sub, c.friction[sel], c.geom[sel], c.body[sel],
                                    c.tangential_force[sel], c.torsion[sel]),
                    )  # fmt: skip
                per_body[k] = self._raster.to_cells(layers)
                canvas[k] = layers.sum(axis=0)
        pressure = self._raster.to_cells(canvas)
        self._pressure[:] = pressure
        area = CELL_AREA_MM2 * 1e-3
        mu = np.ones(2)
        for k, c in enumerate(contacts):
            self._normal_force[k] = c.normal_force.sum()
            self._load[k] = 0.0
            if c.count == 0:
                continue
            f, t, _ = self._wrench(c, np.ones(c.count, bool))
            self._load[k] = [f[0], f[1], t]
            mu[k] = float(c.friction @ c.normal_force) / float(c.normal_force.sum())
            if p.friction is not None:
                mu[k] = p.friction
            if per_body[k] is None:
                seen = float(pressure[k].astype(np.float64).sum()) * area
                regions.append(
                    (k, np.ones(pressure[k].shape, bool), f, t, seen / c.normal_force.sum())
                )
            else:
                owner = np.argmax(per_body[k], axis=0)
                for j, b in enumerate(bodies[k]):
                    f, t, fn = self._wrench(c, c.body == b)
                    mask = owner == j
                    seen = float(per_body[k][j][mask].astype(np.float64).sum()) * area
                    regions.append((k, mask, f, t, seen / fn))
        limit = slip_limit(
            pressure, mu[:, None, None], p.shear_stiffness_kpa_per_mm, p.max_displacement_mm,
            p.min_pressure_kpa,
        )  # fmt: skip
        for k, mask, f, t, frac in regions:
            frac = min(frac, 1.0)
            d = gel_displacement(
                np.where(mask, limit[k], 0.0), frac * f, frac * t, p.shear_stiffness_kpa_per_mm
            )
            self._state[k][mask] = d[mask]
        both = spread_field(np.concatenate([self._state[0], self._state[1]], axis=-1), 0.9 / 1.75)
        self._field[0], self._field[1] = both[..., :2], both[..., 2:]
        self._shear[:] = self._field.transpose(0, 3, 1, 2).reshape(4, GRID_ROWS, GRID_COLS)
        self._outputs()


def _place(scene: PressScene, y: float, z: float, theta: float, yaw: float) -> None:
    """Place the box with an extra rotation ``yaw`` about tool z (tilts its faces off the
    pads)."""
    qx = np.array([np.cos(theta / 2), np.sin(theta / 2), 0.0, 0.0])
    qz = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    q = np.empty(4)
    mujoco.mju_mulQuat(q, qz, qx)
    a = scene._qpos
    scene.data.qpos[a : a + 3] = (0.0, y, z)
    scene.data.qpos[a + 3 : a + 7] = q
    scene.data.qvel[scene._qvel : scene._qvel + 6] = 0.0


@pytest.mark.parametrize("object_type", ["box", "capsule", "two boxes"])
def test_optimised_update_matches_reference_over_press_tilt_twist_push(object_type):
    if object_type == "two boxes":
        scene = PressScene(model=_two_boxes_model(), grip_force=0.0)
        scene.set_object(y=0.006)
    else:
        scene = PressScene(object_type=object_type, grip_force=0.0)
    scene.step(5)
    fast = TactileSensor(scene.model, mode="direct", render_images=True)
    ref = _ReferenceSensor(scene.model, mode="direct", render_images=True)
    for s in (fast, ref):
        s.reset(scene.data)
    y0 = 0.006 if object_type == "two boxes" else 0.0
    steps = [("grip", 2.0 * k) for k in range(1, 6)]
    steps += [("tilt", 0.004 * k) for k in range(1, 5)]  # uneven pressure
    steps += [("load", (0.0, 0.0, 0.01 * k)) for k in range(1, 5)]  # twist
    steps += [("load", (2.5 * k, -1.5 * k, 0.04)) for k in range(1, 9)]  # push, to gross slip
    peak, uneven, slipped = 0.0, 0.0, False
    for kind, value in steps:
        if kind == "grip":
            scene.grip(value)
        elif kind == "tilt":
            _place(scene, y0, 0.0, 0.0, value)
        else:
            scene.push(*value)
        scene.step(1)
        for s in (fast, ref):
            s.update(scene.data)
        scale = max(float(np.abs(ref.shear).max()), 1e-3)
        np.testing.assert_allclose(fast.shear, ref.shear, rtol=0, atol=1e-5 * scale)
        np.testing.assert_allclose(
            fast.pressure, ref.pressure, rtol=0, atol=1e-5 * max(ref.pressure.max(), 1e-3)
        )
        np.testing.assert_allclose(fast.normal_force, ref.normal_force, rtol=1e-12)
        np.testing.assert_allclose(fast.tangential_load, ref.tangential_load, atol=1e-9)
        assert np.abs(fast.images().astype(int) - ref.images().astype(int)).max() <= 1
        peak = max(peak, float(np.abs(ref.shear).max()))
        f = reference_read_pad_contacts(scene.model, scene.data, ref._pad_ids, ref._site_ids)
        f = f[0].normal_force
        if f.size >= 3:
            uneven = max(uneven, float(f.max() / max(f.min(), 1e-9)))
        limit = slip_limit(ref.pressure, 1.0, K, GelParams().max_displacement_mm, 1e-3)
        slipped |= bool(
            (np.hypot(ref._state[..., 0], ref._state[..., 1]) >= limit - 1e-9)[limit > 0].any()
        )
    assert peak > 0.3  # the sequence shears the gel
    assert slipped  # up to (partial) slip
    if object_type != "capsule":  # (line contacts have no plane fit)
        assert uneven > 1.5  # and loads the faces unevenly: the fitted force plane is used


def test_cv_threads_are_scoped_to_the_sensor():
    scene = _pressed()
    before = cv2.getNumThreads()
    s = TactileSensor(scene.model, mode="flow", cv_threads=1)
    s.reset(scene.data)
    s.update(scene.data)
    s.images()
    assert cv2.getNumThreads() == before
    other = TactileSensor(scene.model, mode="flow", cv_threads=None)
    other.reset(scene.data)
    other.update(scene.data)
    np.testing.assert_array_equal(s.shear, other.shear)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="cv_threads"):
            TactileSensor(scene.model, cv_threads=bad)
