"""A tiny two-pad MuJoCo scene for testing and benchmarking the tactile sensor in isolation.

``assets/tactile_test/two_pads.xml``: two force-driven gel pads (sliding along tool x) squeeze a
free ``object`` held by friction alone (no gravity), which a test places and loads with an
external force and torque. The world frame is the tool frame (fingers close along x, z along
the fingers).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

#: Path of the test scene.
TEST_SCENE_PATH = (
    Path(__file__).resolve().parent.parent / "assets" / "tactile_test" / "two_pads.xml"
)

_OBJECT_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
}


def load_test_model(
    object_type: str = "box", object_size: tuple[float, ...] | None = None
) -> mujoco.MjModel:
    """Compile the test scene, optionally with another object shape.

    Args:
        object_type: ``"box"`` (flat faces on both pads), ``"capsule"`` or ``"cylinder"``
            (axis along the geom's z, i.e. along tool z: a line contact on each pad).
        object_size: MuJoCo geom size (m); defaults to the scene's box ``(8, 8, 6) mm`` or a
            capsule/cylinder of radius 8 mm and half length 6 mm.

    Returns:
        The compiled model.
    """
    if object_type not in _OBJECT_TYPES:
        raise ValueError(f"object_type must be one of {sorted(_OBJECT_TYPES)}, got {object_type!r}")
    spec = mujoco.MjSpec.from_file(str(TEST_SCENE_PATH))
    geom = spec.geom("object_geom")
    geom.type = _OBJECT_TYPES[object_type]
    if object_size is None:
        object_size = (0.008, 0.008, 0.006) if object_type == "box" else (0.008, 0.006, 0.0)
    size = np.zeros(3)
    size[: len(object_size)] = object_size
    geom.size = size
    return spec.compile()


class PressScene:
    """Two pads pressing a free object that a test places and loads.

    Args:
        object_type: See :func:`load_test_model`.
        grip_force: Inward force (N) of each finger motor.
        substeps: Physics steps per control step (:meth:`step`).
        model: A pre-built variant of the scene (e.g. with more bodies); overrides
            ``object_type``.

    Attributes:
        model, data: The MuJoCo model and data.

    Example:
        >>> scene = PressScene(grip_force=10.0)
        >>> scene.step(20)
        >>> scene.push(fy=2.0)  # 2 N along tool +y on the held box: it sticks
        >>> scene.step(5)
        >>> bool(abs(scene.object_offset()[0]) < 1e-5)
        True
    """

    def __init__(
        self,
        object_type: str = "box",
        grip_force: float = 10.0,
        substeps: int = 10,
        model: mujoco.MjModel | None = None,
    ) -> None:
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.model = load_test_model(object_type) if model is None else model
        self.data = mujoco.MjData(self.model)
        self.substeps = int(substeps)
        self._body = int(self.model.body("object").id)
        joint = int(self.model.body_jntadr[self._body])
        self._qpos = int(self.model.jnt_qposadr[joint])
        self._qvel = int(self.model.jnt_dofadr[joint])
        self.grip(grip_force)
        mujoco.mj_forward(self.model, self.data)

    def grip(self, force: float) -> None:
        """Set the inward motor force (N) of both fingers; negative opens the gripper."""
        self.data.ctrl[:] = force

    def set_object(self, y: float = 0.0, z: float = 0.0, theta: float = 0.0) -> None:
        """Place the object (at rest) at offset ``(y, z)`` (m) and rotation ``theta`` about x."""
        a = self._qpos
        self.data.qpos[a : a + 3] = (0.0, y, z)
        self.data.qpos[a + 3 : a + 7] = (np.cos(theta / 2), np.sin(theta / 2), 0.0, 0.0)
        self.data.qvel[self._qvel : self._qvel + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def push(self, fy: float = 0.0, fz: float = 0.0, tx: float = 0.0) -> None:
        """Load the object with a force ``(0, fy, fz)`` (N) through its centre and a torque
        ``tx`` (N m) about x; the load stays until the next call."""
        self.data.xfrc_applied[self._body] = (0.0, fy, fz, tx, 0.0, 0.0)

    def object_offset(self) -> np.ndarray:
        """The object's ``(y, z, theta)`` (m, m, rad about x)."""
        a = self._qpos
        w, x = self.data.qpos[a + 3], self.data.qpos[a + 4]
        return np.array([self.data.qpos[a + 1], self.data.qpos[a + 2], 2.0 * np.arctan2(x, w)])

    def step(self, n: int = 1) -> None:
        """Run ``n`` control steps of :attr:`substeps` physics steps each."""
        mujoco.mj_step(self.model, self.data, n * self.substeps)
