"""Pad contacts from MuJoCo and their rasterisation into pressure maps."""

import mujoco
import numpy as np
import pytest

from gromp_envs.tactile.contacts import (
    PadContactReader,
    PressureRaster,
    read_pad_contacts,
)
from gromp_envs.tactile.gel import CELL_AREA_MM2, GRID_COLS, GRID_ROWS
from gromp_envs.tactile.kernels import plane_fit
from gromp_envs.tactile.scene import TEST_SCENE_PATH, PressScene
from tests.reference.tactile import ReferenceRaster, convex_hull_2d, reference_read_pad_contacts

SQUARE = np.array([[-5.0, -4.0], [5.0, -4.0], [5.0, 4.0], [-5.0, 4.0]])


def _force_of(p: np.ndarray) -> float:
    """Total force (N) of a kPa map on the cell grid."""
    return float(p.sum() * CELL_AREA_MM2 / 1000.0)


def test_convex_hull_2d():
    pts = np.vstack([SQUARE[[2, 0, 3, 1]], [[0.0, 0.0], [1.0, 1.0]]])
    hull = convex_hull_2d(pts)
    assert hull.shape == (4, 2)
    assert {tuple(p) for p in hull} == {tuple(p) for p in SQUARE}
    x, y = hull[:, 0], hull[:, 1]
    assert np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) > 0  # counter-clockwise
    line = convex_hull_2d(np.array([[0.0, 0.0], [2.0, 1.0], [1.0, 0.5], [4.0, 2.0]]))
    assert {tuple(p) for p in line} == {(0.0, 0.0), (4.0, 2.0)}
    assert convex_hull_2d(np.ones((3, 2))).shape == (1, 2)
    with pytest.raises(ValueError):
        convex_hull_2d(np.zeros((0, 2)))


def test_uniform_patch_pressure_and_total_force():
    r = PressureRaster(sigma_mm=1.0)
    canvas = r.new_canvas(1)
    r.add_patch(canvas[0], SQUARE, np.full(4, 2.0))
    p = r.to_cells(canvas)
    assert p.shape == (1, GRID_ROWS, GRID_COLS) and p.dtype == np.float32
    assert _force_of(p) == pytest.approx(8.0, rel=1e-4)
    # Interior ~ F / A = 8 N / 80 mm^2 = 100 kPa (up to the 0.44 mm rasterisation).
    assert 90.0 < p[0, 6, 9] < 110.0
    assert p[0, 0, 0] == 0.0 and p[0, 6, 0] == 0.0  # far outside: nothing
    np.testing.assert_allclose(p[0], p[0, ::-1, ::-1], atol=2.0)  # symmetric patch


def test_point_and_segment_contacts():
    r = PressureRaster(sigma_mm=1.0)
    canvas = r.new_canvas(2)
    r.add_patch(canvas[0], np.array([[3.5, -1.75]]), np.array([3.0]))
    r.add_patch(canvas[1], np.array([[0.0, -6.0], [0.0, 6.0]]), np.array([1.0, 1.0]))
    p = r.to_cells(canvas)
    assert _force_of(p[0]) == pytest.approx(3.0, rel=1e-4)
    # (u, v) = (3.5, -1.75) mm is the centre of cell (row 5, col 10.5 -> cols 10/11).
    peak = np.unravel_index(np.argmax(p[0]), p[0].shape)
    assert peak[0] == 5 and peak[1] in (10, 11)
    assert _force_of(p[1]) == pytest.approx(2.0, rel=1e-3)
    cols = p[1].sum(axis=0)
    assert cols[8] + cols[9] > 0.8 * cols.sum()  # a line along v at u = 0


def test_tilted_patch_presses_harder_on_loaded_side():
    r = PressureRaster(sigma_mm=1.0)
    canvas = r.new_canvas(1)
    r.add_patch(canvas[0], SQUARE, np.array([1.0, 3.0, 3.0, 1.0]))  # +u side loaded
    p = r.to_cells(canvas)[0]
    assert _force_of(p) == pytest.approx(8.0, rel=1e-3)
    assert p[6, 11] > 1.5 * p[6, 6]


def test_patch_outside_raster_is_not_felt():
    r = PressureRaster(sigma_mm=1.0)
    canvas = r.new_canvas(1)
    r.add_patch(canvas[0], SQUARE + [60.0, 0.0], np.full(4, 2.0))
    r.add_patch(canvas[0], np.array([[0.0, 40.0]]), np.array([1.0]))
    assert np.all(r.to_cells(canvas) == 0.0)


def test_raster_validation():
    r = PressureRaster(sigma_mm=1.0)
    canvas = r.new_canvas(1)
    with pytest.raises(ValueError):
        r.add_patch(canvas[0], SQUARE, np.full(3, 1.0))
    with pytest.raises(ValueError):
        r.add_patch(canvas[0], SQUARE, -np.ones(4))
    with pytest.raises(ValueError):
        r.add_patch(np.zeros((3, 3), np.float32), SQUARE, np.ones(4))
    with pytest.raises(ValueError):
        PressureRaster(sigma_mm=0.0)


def test_read_pad_contacts_in_gel_frame():
    scene = PressScene(grip_force=10.0)
    scene.step(30)
    m, d = scene.model, scene.data
    pads = (m.geom("left_pad").id, m.geom("right_pad").id)
    sites = (m.site("left_gel").id, m.site("right_gel").id)
    left, right = read_pad_contacts(m, d, pads, sites)
    obj = m.body("object").id
    for c in (left, right):
        assert c.count == 4  # box face on box face: the corners of the overlap
        assert c.normal_force.sum() == pytest.approx(10.0, rel=1e-3)
        np.testing.assert_array_equal(c.body, obj)
        # The object's 16 x 12 mm face, centred on the gel: u = +-8 mm, v = +-6 mm.
        np.testing.assert_allclose(np.abs(c.uv_mm), np.tile([8.0, 6.0], (4, 1)), atol=0.05)
        assert np.all(np.abs(c.normal_mm) < 0.5)
    scene.grip(-5.0)
    scene.step(20)
    assert all(c.count == 0 for c in read_pad_contacts(m, d, pads, sites))
    with pytest.raises(ValueError):
        read_pad_contacts(m, d, pads, sites[:1])


def test_no_contacts_on_empty_data():
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><site name="s"/><geom name="g" size="0.1"/></worldbody></mujoco>'
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    (c,) = read_pad_contacts(model, data, (0,), (0,))
    assert c.count == 0 and c.uv_mm.shape == (0, 2)


@pytest.mark.parametrize("cone", ["pyramidal", "elliptic"])
@pytest.mark.parametrize("condims", [(1, 1), (3, 3), (4, 6)])
def test_normal_forces_match_mj_contact_force(cone, condims):
    spec = mujoco.MjSpec.from_file(str(TEST_SCENE_PATH))
    spec.option.cone = getattr(mujoco.mjtCone, f"mjCONE_{cone.upper()}")
    spec.geom("object_geom").condim = condims[0]
    spec.geom("left_pad").condim = condims[1]  # mixed contact dimensions on the two pads
    spec.geom("right_pad").condim = condims[0]
    scene = PressScene(model=spec.compile())
    scene.set_object(0.0, 0.0, 0.05)
    scene.step(20)
    if condims[0] > 1 and condims[1] > 1:
        scene.push(fy=3.0, fz=-1.0)  # a tangential load the friction holds
    scene.step(10)
    m, d = scene.model, scene.data
    assert d.ncon == 8
    expected = np.empty(d.ncon)
    buf = np.zeros(6)
    for i in range(d.ncon):
        mujoco.mj_contactForce(m, d, i, buf)
        expected[i] = buf[0]
    # The reader's forces (read from efc_force in the compiled gather), pad by pad in contact order.
    pads = (m.geom("left_pad").id, m.geom("right_pad").id)
    sites = (m.site("left_gel").id, m.site("right_gel").id)
    read = PadContactReader(m, pads, sites)(d)
    got = [c.normal_force for c in read]
    for pad, forces in zip(pads, got):
        mine = [i for i in range(d.ncon) if pad in d.contact.geom[i]]
        np.testing.assert_allclose(forces, expected[mine], rtol=1e-12, atol=1e-12)
    assert sum(f.size for f in got) == d.ncon
    assert expected.sum() == pytest.approx(20.0, rel=1e-3)
    # Tangential forces and torsion as mj_contactForce gives them (pyramidal cones rebuilt from
    # their edge forces), and they balance the load on the held object.
    want = reference_read_pad_contacts(m, d, pads, sites)
    for g, w in zip(read, want):
        np.testing.assert_allclose(g.tangential_force, w.tangential_force, atol=1e-9)
        np.testing.assert_allclose(g.torsion, w.torsion, atol=1e-9)
    if condims[0] > 1 and condims[1] > 1:
        # the pads hold the object against the push: left u = -y, right u = +y, v = +z
        (fu_l, fv_l), (fu_r, fv_r) = (c.tangential_force.sum(axis=0) for c in read)
        assert fu_r - fu_l == pytest.approx(3.0, rel=0.02)
        assert fv_l + fv_r == pytest.approx(-1.0, rel=0.02)


def _random_patches(rng: np.random.Generator, count: int):
    """Convex patches of 3-6 contacts: random sizes, positions (some off the raster), tilts."""
    for k in range(count):
        n = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        radius = rng.uniform(0.3, 14.0, 2)
        centre = rng.uniform([-22.0, -17.0], [22.0, 17.0])
        pts = centre + np.stack([radius[0] * np.cos(ang), radius[1] * np.sin(ang)], axis=-1)
        tilt = rng.uniform(0.0, 0.4 if k % 3 else 2.0)  # every third patch clips the plane
        forces = np.maximum(1.0 + tilt * rng.standard_normal(n), 0.0) * rng.uniform(0.1, 5.0)
        if k % 5 == 0:
            forces[:] = forces.mean()  # uniform patches too
        yield pts, forces


def test_optimised_raster_matches_reference_implementation():
    fast, ref = PressureRaster(sigma_mm=1.0), ReferenceRaster(sigma_mm=1.0)
    rng = np.random.default_rng(3)
    clipped = 0
    for pts, forces in _random_patches(rng, 300):
        a, b = fast.new_canvas(1), ref.new_canvas(1)
        fast.add_patch(a[0], pts, forces)
        ref.add_patch(b[0], pts, forces)
        scale = max(float(np.abs(b).max()), 1e-9)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-5 * scale)
        np.testing.assert_allclose(fast.to_cells(a), ref.to_cells(b), rtol=0, atol=1e-5 * scale)
        clipped += int(forces.min() < 0.2 * forces.mean())
    assert clipped > 10  # the clipped-plane path was exercised


def test_plane_fit_equals_least_squares():
    rng = np.random.default_rng(4)
    for n in (3, 4, 7):
        pts = rng.uniform(-10, 10, (n, 2))
        f = rng.uniform(0.1, 3.0, n)
        A = np.column_stack([np.ones(n), pts])
        ok, *coef = plane_fit(pts[:, 0].copy(), pts[:, 1].copy(), f)
        assert ok
        expected = np.linalg.lstsq(A, f, rcond=None)[0]
        np.testing.assert_allclose(coef, expected, rtol=1e-9, atol=1e-12)
    # collinear points have no plane
    line = np.array([0.0, 1.0, 2.0])
    assert not plane_fit(line, line.copy(), np.array([1.0, 2.0, 3.0]))[0]


@pytest.mark.parametrize("cone", [mujoco.mjtCone.mjCONE_PYRAMIDAL, mujoco.mjtCone.mjCONE_ELLIPTIC])
def test_reader_matches_reference_reader_with_two_bodies(cone):
    spec = mujoco.MjSpec.from_file(str(TEST_SCENE_PATH))
    spec.geom("object_geom").size = (0.008, 0.004, 0.006)
    other = spec.worldbody.add_body(name="other", pos=(0.0, -0.006, 0.0))
    other.add_freejoint()
    other.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.008, 0.004, 0.006), mass=0.02)
    model = spec.compile()
    model.opt.cone = cone
    scene = PressScene(model=model)
    scene.set_object(y=0.006, theta=0.05)
    scene.step(30)
    m = scene.model
    pads = (m.geom("left_pad").id, m.geom("right_pad").id)
    sites = (m.site("left_gel").id, m.site("right_gel").id)
    reader = PadContactReader(m, pads, sites)
    for _ in range(3):
        got, want = reader(scene.data), reference_read_pad_contacts(m, scene.data, pads, sites)
        assert [c.count for c in got] == [c.count for c in want] and got[0].count >= 4
        for g, w in zip(got, want):
            for name in ("uv_mm", "normal_mm", "normal_force", "friction", "tangential_force"):
                np.testing.assert_allclose(getattr(g, name), getattr(w, name), atol=1e-9)
            np.testing.assert_array_equal(g.geom, w.geom)
            np.testing.assert_array_equal(g.body, w.body)
        assert len(set(got[0].body.tolist())) == 2  # both boxes touch the left pad
        scene.push(fz=1.0 + len(want))
        scene.step(1)


def test_reader_counts_a_pad_on_pad_contact_for_both_pads():
    scene = PressScene(grip_force=10.0)
    scene.set_object(y=0.05)  # move the object out: the pads close onto each other
    scene.step(60)
    m = scene.model
    pads = (m.geom("left_pad").id, m.geom("right_pad").id)
    sites = (m.site("left_gel").id, m.site("right_gel").id)
    got = PadContactReader(m, pads, sites)(scene.data)
    want = reference_read_pad_contacts(m, scene.data, pads, sites)
    assert [c.count for c in got] == [c.count for c in want] and got[0].count > 0
    assert set(got[0].geom.tolist()) == {pads[1]} and set(got[1].geom.tolist()) == {pads[0]}
    for g, w in zip(got, want):
        np.testing.assert_allclose(g.uv_mm, w.uv_mm, atol=1e-9)
        np.testing.assert_array_equal(g.geom, w.geom)


def test_reader_validation():
    m = PressScene().model
    with pytest.raises(ValueError, match="one site per pad"):
        PadContactReader(m, (0, 1), (0,))
    with pytest.raises(ValueError, match="distinct"):
        PadContactReader(m, (1, 1), (0, 1))
    with pytest.raises(ValueError, match="out of range"):
        PadContactReader(m, (0, m.ngeom), (0, 1))
