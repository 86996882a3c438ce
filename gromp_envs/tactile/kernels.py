"""The compiled tactile kernels, re-exported from the stage modules that hold them.

Each stage keeps its compiled inner loops next to its model (see
:mod:`gromp_envs.tactile.compile`); this module keeps the names importable from one place:

* contacts (:mod:`gromp_envs.tactile.contacts`): :func:`gather_pad_contacts` (active pad
  contacts, their forces from ``efc_force`` and positions in each gel frame);
* pressure (:mod:`gromp_envs.tactile.pressure`): :func:`raster_patches` (contact patches
  splatted into a pressure raster), :func:`hull_indices`, :func:`plane_fit`,
  :func:`raster_to_cells`;
* gel (:mod:`gromp_envs.tactile.gel`): :func:`gel_solve` (the elastic stick-slip displacement
  of the contact cells under a load) and :func:`spread_cells`;
* render (:mod:`gromp_envs.tactile.render`): :func:`gel_maps` and :func:`compose_gel`;
* flow (:mod:`gromp_envs.tactile.flow`): :func:`pool_flow`;
* sensor (:mod:`gromp_envs.tactile.sensor`): :func:`sensor_update`, the whole update from the
  contact list to the shear field.
"""

from gromp_envs.tactile.contacts import gather_pad_contacts
from gromp_envs.tactile.flow import pool_flow
from gromp_envs.tactile.gel import gel_solve, spread_cells
from gromp_envs.tactile.pressure import hull_indices, plane_fit, raster_patches, raster_to_cells
from gromp_envs.tactile.render import compose_gel, gel_maps
from gromp_envs.tactile.sensor import sensor_update

__all__ = [
    "compose_gel",
    "gather_pad_contacts",
    "gel_maps",
    "gel_solve",
    "hull_indices",
    "plane_fit",
    "pool_flow",
    "raster_patches",
    "raster_to_cells",
    "sensor_update",
    "spread_cells",
]
