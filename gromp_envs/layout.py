"""The observation layout of the GrOMP envs: one definition of each shape and mode constant.

Pure Python (no numpy, no MuJoCo), so the dataset schema, the policies and the fake env share
it cheaply. :mod:`gromp_envs.tactile.gel` (the gel model), :mod:`gromp_envs.core.sensing` (the
env's sensor adapter) and :mod:`gromp_envs.data.schema` (the stored arrays) re-export from here.
"""

#: Number of gel cells along the pad's v axis (image rows).
GRID_ROWS = 13
#: Number of gel cells along the pad's u axis (image columns).
GRID_COLS = 18
#: Cell pitch in millimetres.
CELL_PITCH_MM = 1.75
#: Raw image pixels per cell along each axis.
PX_PER_CELL = 8
#: Raw gel image height (pixels, along v).
IMAGE_HEIGHT = GRID_ROWS * PX_PER_CELL
#: Raw gel image width (pixels, along u).
IMAGE_WIDTH = GRID_COLS * PX_PER_CELL

#: Shear field shape: (x_L, y_L, x_R, y_R) x rows (v) x columns (u).
SHEAR_SHAPE = (4, GRID_ROWS, GRID_COLS)
#: Pressure field shape: (left, right) x rows x columns.
PRESSURE_SHAPE = (2, GRID_ROWS, GRID_COLS)
#: One raw gel image: H x W x RGB.
GEL_IMAGE_SHAPE = (IMAGE_HEIGHT, IMAGE_WIDTH, 3)
#: Both raw gel images: (left, right) x H x W x RGB (``obs["tactile_rgb"]``).
IMAGE_SHAPE = (2, *GEL_IMAGE_SHAPE)
#: Proprioception: the measured tool pose as pose9.
PROPRIO_SHAPE = (9,)
#: Accepted tactile modes (``gym.make(..., tactile=...)``); the first is the default.
TACTILE_MODES = ("flow", "direct")

__all__ = [
    "CELL_PITCH_MM",
    "GEL_IMAGE_SHAPE",
    "GRID_COLS",
    "GRID_ROWS",
    "IMAGE_HEIGHT",
    "IMAGE_SHAPE",
    "IMAGE_WIDTH",
    "PRESSURE_SHAPE",
    "PROPRIO_SHAPE",
    "PX_PER_CELL",
    "SHEAR_SHAPE",
    "TACTILE_MODES",
]
