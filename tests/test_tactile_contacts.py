"""Pad contacts from MuJoCo and their rasterisation into pressure maps."""

import mujoco
import numpy as np
import pytest

from gromp_envs.tactile.contacts import (
    PressureRaster,
    contact_normal_forces,
    convex_hull_2d,
    read_pad_contacts,
)
from gromp_envs.tactile.gel import CELL_AREA_MM2, GRID_COLS, GRID_ROWS
from gromp_envs.tactile.scene import TEST_SCENE_PATH, PressScene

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
    scene.step(30)
    m, d = scene.model, scene.data
    assert d.ncon == 8
    expected = np.empty(d.ncon)
    buf = np.zeros(6)
    for i in range(d.ncon):
        mujoco.mj_contactForce(m, d, i, buf)
        expected[i] = buf[0]
    got = contact_normal_forces(m, d, np.arange(d.ncon))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    assert expected.sum() == pytest.approx(20.0, rel=1e-3)
