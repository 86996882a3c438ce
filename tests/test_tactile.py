"""The TactileSensor facade on the two-pad test scene (assets/tactile_test/two_pads.xml).

The scene's world frame is the tool frame: fingers close along x, z points along the fingers.
Left gel: u = -y, v = +z; right gel: u = +y, v = +z (shear channels x_L, y_L, x_R, y_R).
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
    GRID_COLS,
    GRID_ROWS,
    bristle_update,
    rigid_increment,
    slip_limit,
    spread_field,
)
from gromp_envs.tactile.scene import TEST_SCENE_PATH, PressScene, load_test_model
from tests.test_tactile_contacts import ReferenceRaster, reference_read_pad_contacts

#: Interior cells of the 16 x 12 mm contact patch of the test box (rows 4..8, cols 5..12).
PATCH = (slice(4, 9), slice(5, 13))


def _pressed(object_type: str = "box", grip: float = 10.0) -> PressScene:
    scene = PressScene(object_type=object_type, grip_force=grip)
    scene.step(30)
    return scene


def _curl(fx: np.ndarray, fy: np.ndarray) -> float:
    """Mean curl d fy / d u - d fx / d v over the patch interior."""
    c = np.gradient(fy, axis=1) - np.gradient(fx, axis=0)
    return float(c[PATCH].mean())


def _drive(scene, sensors, poses):
    out = []
    for y, z, th in poses:
        scene.set_object(y, z, th)
        scene.step(1)
        for s in sensors:
            s.update(scene.data)
        out.append([s.shear for s in sensors])
    return np.array(out)  # (T, n_sensors, 4, 13, 18)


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
    shear = _drive(scene, (direct, flow), [(0.001 * k, 0.0005 * k, 0.02 * k) for k in range(5)])
    assert np.all(shear[:, 0] == 0.0)
    assert np.all(direct.pressure == 0.0) and np.all(direct.normal_force == 0.0)
    assert np.abs(shear[:, 1]).max() < 0.02
    np.testing.assert_array_equal(flow.images(), flow.reference_images())


@pytest.mark.parametrize("mode", ["direct", "flow"])
def test_inhand_translation_gives_uniform_field_with_mirrored_u(mode):
    scene = _pressed()
    s = TactileSensor(scene.model, mode=mode)
    s.reset(scene.data)
    # Slide 0.2 mm along tool +y (below the ~0.9 mm slip limit): u_L = -y, u_R = +y.
    shear = _drive(scene, [s], [(0.00005 * k, 0.0, 0.0) for k in range(1, 5)])[-1, 0]
    xl, yl, xr, yr = (ch[PATCH] for ch in shear)
    tol = 0.3 if mode == "flow" else 0.05
    assert xl.mean() == pytest.approx(-0.2, rel=tol)
    assert xr.mean() == pytest.approx(0.2, rel=tol)
    assert abs(yl.mean()) < 0.02 and abs(yr.mean()) < 0.02
    assert xl.std() < 0.25 * abs(xl.mean()) and xr.std() < 0.25 * abs(xr.mean())
    # Then along tool +z: v = +z on both gels.
    shear = _drive(scene, [s], [(0.0002, 0.00005 * k, 0.0) for k in range(1, 4)])[-1, 0]
    assert shear[1][PATCH].mean() > 0.1 and shear[3][PATCH].mean() > 0.1


@pytest.mark.parametrize("mode", ["direct", "flow"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_inhand_rotation_gives_curl_following_the_rotation(mode, sign):
    scene = _pressed()
    s = TactileSensor(scene.model, mode=mode)
    s.reset(scene.data)
    # Rotate about tool +x: +x is the right gel's normal and minus the left gel's.
    shear = _drive(scene, [s], [(0.0, 0.0, sign * 0.008 * k) for k in range(1, 4)])[-1, 0]
    curl_l, curl_r = _curl(shear[0], shear[1]), _curl(shear[2], shear[3])
    assert sign * curl_r > 0.01 and sign * curl_l < -0.01
    assert curl_r == pytest.approx(-curl_l, rel=0.3)
    # Rotation about the patch centre: no net translation.
    assert abs(shear[0][PATCH].mean()) < 0.02 and abs(shear[3][PATCH].mean()) < 0.02


def test_flow_and_direct_agree_over_press_twist_slide():
    scene = PressScene(grip_force=0.0)
    scene.step(5)
    direct = TactileSensor(scene.model, mode="direct")
    flow = TactileSensor(scene.model, mode="flow")
    for s in (direct, flow):
        s.reset(scene.data)
    poses = []
    for k in range(6):  # press
        scene.grip(2.0 * k)
        poses.append((0.0, 0.0, 0.0))
    poses += [(0.0, 0.0, 0.006 * k) for k in range(1, 8)]  # twist
    poses += [(0.00006 * k, -0.00004 * k, 0.042) for k in range(1, 10)]  # slide
    poses += [(0.00054 - 0.0001 * k, -0.00036, 0.042 - 0.01 * k) for k in range(1, 8)]  # back
    shear = _drive(scene, (direct, flow), poses)
    a, b = shear[:, 0].ravel(), shear[:, 1].ravel()
    assert np.abs(a).max() > 0.3  # the sequence does deform the gel
    assert np.corrcoef(a, b)[0, 1] >= 0.9
    assert 0.6 < float(a @ b / (a @ a)) < 1.3  # comparable magnitude (flow under-reads a bit)


def test_saturation_at_slip_limit_and_relaxation():
    scene = _pressed()
    params = GelParams()
    s = TactileSensor(scene.model, mode="direct", params=params)
    s.reset(scene.data)
    # Push 4 mm along tool -z in 0.2 mm steps, far beyond the slip limit (~0.9 mm).
    k_shear = params.shear_stiffness_kpa_per_mm
    mags = []
    for k in range(1, 21):
        shear = _drive(scene, [s], [(0.0, -0.0002 * k, 0.0)])[0, 0]
        limit = slip_limit(s.pressure, 1.0, k_shear, params.max_displacement_mm)
        bristles = np.hypot(s._state[..., 0], s._state[..., 1])
        assert np.all(bristles <= limit + 1e-9)  # every cell within its own slip limit
        mag = np.hypot(shear[0::2], shear[1::2])
        assert mag.max() <= limit.max() + 1e-6  # the smoothed field too
        mags.append(mag)
    assert mags[-1].max() <= params.max_displacement_mm
    # Saturated: the loaded cells sit exactly at their slip limit (the contact slides).
    loaded = limit > 0.1
    assert loaded.sum() > 40
    np.testing.assert_allclose(bristles[loaded], limit[loaded], rtol=1e-9)
    patch = (slice(2, 6), slice(5, 13))  # the face now covers rows 0..6
    assert shear[1][patch].mean() < -0.5 and shear[3][patch].mean() < -0.5  # v = +z on both
    # Unload: open the gripper, the gel relaxes to exactly zero.
    scene.grip(-5.0)
    shear = _drive(scene, [s], [(0.0, -0.004, 0.0)] * 10)[:, 0]
    assert np.all(shear[-1] == 0.0)


def test_friction_override_and_stiffness_scale_the_field():
    scene = _pressed()
    sensors = [
        TactileSensor(scene.model, mode="direct", params=GelParams(friction=0.0)),
        TactileSensor(scene.model, mode="direct"),
        TactileSensor(scene.model, mode="direct", params=GelParams(shear_stiffness_kpa_per_mm=200)),
    ]
    for s in sensors:
        s.reset(scene.data)
    shear = _drive(scene, sensors, [(0.0003 * k, 0.0, 0.0) for k in range(1, 8)])[-1]
    assert np.all(shear[0] == 0.0)  # frictionless: slides freely, no shear
    soft, stiff = np.abs(shear[1][0][PATCH]).mean(), np.abs(shear[2][0][PATCH]).mean()
    assert stiff == pytest.approx(soft / 4, rel=0.15)  # saturated at mu p / k


def test_images_deterministic_and_pressure_dependent():
    scene = _pressed()
    a = TactileSensor(scene.model, mode="direct", render_images=True)
    b = TactileSensor(scene.model, mode="direct")  # lazy rendering
    for s in (a, b):
        s.reset(scene.data)
    _drive(scene, (a, b), [(0.0001, 0.0, 0.01)])
    np.testing.assert_array_equal(a.images(), b.images())
    diff = np.abs(a.images().astype(int) - a.reference_images().astype(int)).sum(axis=-1)
    assert diff[:, 40:64, 50:94].mean() > 20  # the loaded patch is lit
    assert diff[:, :8, :8].max() == 0  # far from the contact nothing changes
    # A different texture seed gives different images of the same state.
    c = TactileSensor(scene.model, mode="direct", texture_seed=5)
    c.reset(scene.data)
    assert np.abs(c.images().astype(int) - a.images().astype(int)).mean() > 5


def test_reset_clears_the_stick_state():
    scene = _pressed()
    s = TactileSensor(scene.model, mode="direct")
    s.reset(scene.data)
    _drive(scene, [s], [(0.0002, 0.0, 0.0)])
    assert np.abs(s.shear).max() > 0.05
    s.reset(scene.data)
    assert np.all(s.shear == 0.0) and s.pressure.max() > 0


def test_line_contact_of_a_capsule():
    scene = _pressed("capsule")
    s = TactileSensor(scene.model, mode="direct")
    s.reset(scene.data)
    p = s.pressure[0]
    cols = p.sum(axis=0)
    assert cols[7:11].sum() > 0.9 * cols.sum()  # a line along v (tool z) at u = 0
    assert (p.sum(axis=1) > 0).sum() >= 7  # extended along v
    np.testing.assert_allclose(s.normal_force, 10.0, rtol=1e-2)


def test_two_bodies_on_one_pad_each_drag_their_own_cells():
    # Two 8 mm wide boxes side by side (tool y = +-6 mm): only the moved one shears the gel.
    spec = mujoco.MjSpec.from_file(str(TEST_SCENE_PATH))
    spec.geom("object_geom").size = (0.008, 0.004, 0.006)
    other = spec.worldbody.add_body(name="other", mocap=True, pos=(0.0, -0.006, 0.0))
    other.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.008, 0.004, 0.006))
    scene = PressScene(model=spec.compile())
    scene.set_object(y=0.006)
    scene.step(30)
    s = TactileSensor(scene.model, mode="direct")
    s.reset(scene.data)
    np.testing.assert_allclose(s.normal_force, 10.0, rtol=1e-3)
    shear = _drive(scene, [s], [(0.006, 0.0001 * k, 0.0) for k in range(1, 4)])[-1, 0]
    # Left gel: u = -y, so the moved object (y = +6 mm) sits at u = -6 mm (cols 3..7).
    yl = shear[1]
    assert yl[4:9, 3:7].mean() > 0.2
    assert np.abs(yl[4:9, 11:15]).max() < 0.02
    # Right gel: u = +y, the moved object at u = +6 mm.
    yr = shear[3]
    assert yr[4:9, 11:15].mean() > 0.2 and np.abs(yr[4:9, 3:7]).max() < 0.02


@pytest.mark.parametrize("mode", ["direct", "flow"])
def test_pickle_and_deepcopy_continue_identically(mode):
    scene = _pressed()
    s = TactileSensor(scene.model, mode=mode)
    s.reset(scene.data)
    _drive(scene, [s], [(0.0001, 0.0, 0.01)])
    clones = [pickle.loads(pickle.dumps(s)), copy.deepcopy(s)]
    shear = _drive(scene, [s, *clones], [(0.0002, 0.0001, 0.02), (0.0003, 0.0, 0.03)])
    for c in range(1, 3):
        np.testing.assert_array_equal(shear[:, c], shear[:, 0])
        np.testing.assert_array_equal(clones[c - 1].images(), s.images())


def test_flow_shear_does_not_depend_on_rgb_rendering():
    scene = _pressed()
    a = TactileSensor(scene.model, mode="flow")
    b = TactileSensor(scene.model, mode="flow", render_images=True)
    for s in (a, b):
        s.reset(scene.data)
    shear = _drive(scene, (a, b), [(0.0001 * k, 0.0, 0.01 * k) for k in range(1, 4)])
    np.testing.assert_array_equal(shear[:, 0], shear[:, 1])
    np.testing.assert_array_equal(a.images(), b.images())


class _ReferenceSensor(TactileSensor):
    """The sensor as first written (per-pad contact reading, original rasteriser, numpy motion
    and stick-slip step), to check the optimised update against."""

    def __init__(self, model, mode="direct", **kw):
        super().__init__(model, mode, **kw)
        self._raster = ReferenceRaster(self.params.pressure_sigma_mm)

    def _planar_motion(self, data, site, body):
        xpos0, xmat0, spos0, smat0 = self._prev
        Rs0 = smat0[site].reshape(3, 3)
        Rs1 = data.site_xmat[site].reshape(3, 3)
        R0 = Rs0.T @ xmat0[body].reshape(3, 3)
        R1 = Rs1.T @ data.xmat[body].reshape(3, 3)
        p0 = (xpos0[body] - spos0[site]) @ Rs0
        p1 = (data.xpos[body] - data.site_xpos[site]) @ Rs1
        Rd = R1 @ R0.T
        td = (p1 - Rd @ p0) * 1000.0
        return float(np.arctan2(Rd[1, 0] - Rd[0, 1], Rd[0, 0] + Rd[1, 1])), td[:2]

    def _add_patches(self, layer, c):
        if c.count:
            self._raster.add_patches(layer, c.uv_mm, c.normal_force, c.geom)

    def _measure(self, data, move):
        p = self.params
        contacts = reference_read_pad_contacts(self.model, data, self._pad_ids, self._site_ids)
        if contacts[0].count == 0 and contacts[1].count == 0:
            for a in (self._state, self._field, self._pressure, self._normal_force):
                a[:] = 0.0
            self._no_contact()
            return
        canvas = self._raster.new_canvas(2)
        bodies = [np.unique(c.body) for c in contacts]
        for k, c in enumerate(contacts):
            if bodies[k].size == 1:
                self._add_patches(canvas[k], c)
        pressure = self._raster.to_cells(canvas)
        mu, theta, trans = np.full(2, 1.0), np.zeros(2), np.zeros((2, 2))
        owners = [None, None]
        for k, c in enumerate(contacts):
            self._normal_force[k] = c.normal_force.sum()
            if c.count == 0:
                continue
            mu[k] = float(c.friction @ c.normal_force) / float(c.normal_force.sum())
            if p.friction is not None:
                mu[k] = p.friction
            if bodies[k].size > 1:
                layers = self._raster.new_canvas(bodies[k].size)
                for j, b in enumerate(bodies[k]):
                    sel = c.body == b
                    sub = [a[sel] for a in (c.uv_mm, c.normal_mm, c.normal_force)]
                    self._add_patches(
                        layers[j], PadContacts(*sub, c.friction[sel], c.geom[sel], c.body[sel])
                    )
                per_body = self._raster.to_cells(layers)
                pressure[k] = per_body.sum(axis=0)
                owners[k] = (bodies[k], bodies[k][np.argmax(per_body, axis=0)])
            elif move:
                theta[k], trans[k] = self._planar_motion(data, self._site_ids[k], bodies[k][0])
        self._pressure[:] = pressure
        points = self._centers + self._state
        increment = rigid_increment(points, theta[:, None, None], trans[:, None, None, :])
        for k, own in enumerate(owners):
            if own is not None and move:
                for b in own[0]:
                    th, t = self._planar_motion(data, self._site_ids[k], int(b))
                    sel = own[1] == b
                    increment[k][sel] = rigid_increment(points[k][sel], th, t)
        limit = slip_limit(
            pressure,
            mu[:, None, None],
            p.shear_stiffness_kpa_per_mm,
            p.max_displacement_mm,
            p.min_pressure_kpa,
        )
        self._state[:] = bristle_update(self._state, increment, limit)
        both = spread_field(np.concatenate([self._state[0], self._state[1]], axis=-1), 0.9 / 1.75)
        self._field[0], self._field[1] = both[..., :2], both[..., 2:]
        self._shear[:] = self._field.transpose(0, 3, 1, 2).reshape(4, GRID_ROWS, GRID_COLS)
        self._outputs()


def _tilt(scene: PressScene, y: float, z: float, theta: float, yaw: float) -> None:
    """Object pose with an extra rotation ``yaw`` about tool z (tilts its faces off the pads)."""
    qx = np.array([np.cos(theta / 2), np.sin(theta / 2), 0.0, 0.0])
    qz = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    q = np.empty(4)
    mujoco.mju_mulQuat(q, qz, qx)
    scene.data.mocap_pos[0] = (0.0, y, z)
    scene.data.mocap_quat[0] = q


@pytest.mark.parametrize("object_type", ["box", "capsule", "two boxes"])
def test_optimised_update_matches_reference_over_press_tilt_twist_slide(object_type):
    if object_type == "two boxes":
        spec = mujoco.MjSpec.from_file(str(TEST_SCENE_PATH))
        spec.geom("object_geom").size = (0.008, 0.004, 0.006)
        other = spec.worldbody.add_body(name="other", mocap=True, pos=(0.0, -0.006, 0.0))
        other.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.008, 0.004, 0.006))
        scene = PressScene(model=spec.compile(), grip_force=0.0)
    else:
        scene = PressScene(object_type=object_type, grip_force=0.0)
    scene.step(5)
    fast = TactileSensor(scene.model, mode="direct", render_images=True)
    ref = _ReferenceSensor(scene.model, mode="direct", render_images=True)
    for s in (fast, ref):
        s.reset(scene.data)
    poses = [(0.0, 0.0, 0.0, 0.0)] * 5
    poses += [(0.0, 0.0, 0.0, 0.004 * k) for k in range(1, 6)]  # tilt: uneven pressure
    poses += [(0.0, 0.0, 0.008 * k, 0.02) for k in range(1, 7)]  # twist
    poses += [(0.0001 * k, -0.00005 * k, 0.048, 0.02 - 0.004 * k) for k in range(1, 9)]  # slide
    peak, uneven = 0.0, 0.0
    for k, pose in enumerate(poses):
        scene.grip(min(2.0 * k, 10.0))
        _tilt(scene, *pose)
        scene.step(1)
        for s in (fast, ref):
            s.update(scene.data)
        scale = max(float(np.abs(ref.shear).max()), 1e-3)
        np.testing.assert_allclose(fast.shear, ref.shear, rtol=0, atol=1e-5 * scale)
        np.testing.assert_allclose(
            fast.pressure, ref.pressure, rtol=0, atol=1e-5 * max(ref.pressure.max(), 1e-3)
        )
        np.testing.assert_allclose(fast.normal_force, ref.normal_force, rtol=1e-12)
        assert np.abs(fast.images().astype(int) - ref.images().astype(int)).max() <= 1
        peak = max(peak, float(np.abs(ref.shear).max()))
        f = reference_read_pad_contacts(scene.model, scene.data, ref._pad_ids, ref._site_ids)
        f = f[0].normal_force
        if f.size >= 3:
            uneven = max(uneven, float(f.max() / max(f.min(), 1e-9)))
    assert peak > 0.3  # the sequence shears the gel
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
