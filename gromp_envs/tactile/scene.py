"""A tiny two-pad MuJoCo scene for testing and benchmarking the tactile sensor in isolation.

``assets/tactile_test/two_pads.xml``: two force-driven gel pads (sliding along tool x) squeeze a
mocap-driven ``object`` whose in-hand pose is scripted exactly. The world frame is the tool
frame (fingers close along x, z along the fingers).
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
    """Two pads pressing a scripted object.

    Args:
        object_type: See :func:`load_test_model`.
        grip_force: Inward force (N) of each finger motor.
        substeps: Physics steps per control step (:meth:`step`).
        model: A pre-built variant of the scene (e.g. with more bodies); overrides
            ``object_type``.

    Attributes:
        model, data: The MuJoCo model and data.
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
        self._mocap = int(self.model.body_mocapid[self.model.body("object").id])
        self.grip(grip_force)
        mujoco.mj_forward(self.model, self.data)

    def grip(self, force: float) -> None:
        """Set the inward motor force (N) of both fingers; negative opens the gripper."""
        self.data.ctrl[:] = force

    def set_object(self, y: float = 0.0, z: float = 0.0, theta: float = 0.0) -> None:
        """Place the object at in-hand offset ``(y, z)`` (m) and rotation ``theta`` about tool x."""
        self.data.mocap_pos[self._mocap] = (0.0, y, z)
        self.data.mocap_quat[self._mocap] = (np.cos(theta / 2), np.sin(theta / 2), 0.0, 0.0)

    def step(self, n: int = 1) -> None:
        """Run ``n`` control steps of :attr:`substeps` physics steps each."""
        for _ in range(n * self.substeps):
            mujoco.mj_step(self.model, self.data)
