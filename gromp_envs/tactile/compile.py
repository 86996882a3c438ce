"""How the tactile stages compile their inner loops: one set of numba options for all of them.

The sensor runs once per control step on a handful of contacts and two small images, so its
cost is the per-call overhead of many small numpy/OpenCV operations rather than arithmetic.
Each stage module (:mod:`~gromp_envs.tactile.contacts`, :mod:`~gromp_envs.tactile.pressure`,
:mod:`~gromp_envs.tactile.gel`, :mod:`~gromp_envs.tactile.render`, :mod:`~gromp_envs.tactile.flow`)
therefore holds, next to its model, compiled kernels that do the per-contact and per-pixel work
in one call each, and :func:`gromp_envs.tactile.sensor.sensor_update` chains them for a whole
update. Kernels are pure functions of their arguments (outputs are written into arrays the caller
passes), compiled on first use and cached on disk next to their module (``cache=True``); they
take no input checks: the wrapping classes validate.
"""

import numba

#: Decorator of every tactile kernel.
njit = numba.njit(cache=True, nogil=True)

__all__ = ["njit"]
