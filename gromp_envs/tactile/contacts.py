"""Reading gel-pad contacts from MuJoCo: where each one lies on the gel and how hard it pushes.

:func:`read_pad_contacts` collects every active contact of the pad geoms, expressed in each
pad's gel site frame (millimetres; ``u, v`` in the gel plane, ``n`` along the inward normal),
with its normal force, the tangential force it exerts on the pad and its torsional torque, as
:func:`mujoco.mj_contactForce` gives them; :class:`PadContactReader` does the same for fixed
pads every step (the sensor's hot path), in one compiled pass over the contact list
(:func:`gather_pad_contacts`).

The pressure map built from these contacts lives in :mod:`gromp_envs.tactile.pressure`;
:class:`~gromp_envs.tactile.pressure.PressureRaster`, its kernels and
:data:`~gromp_envs.tactile.pressure.MIN_PLANE_FRACTION` are re-exported here for existing
imports.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.tactile.compile import njit as _jit
from gromp_envs.tactile.gel import CELL_PITCH_MM, GRID_COLS, GRID_ROWS  # noqa: F401 (re-exported)
from gromp_envs.tactile.pressure import (  # noqa: F401 (re-exported)
    MIN_PLANE_FRACTION,
    PressureRaster,
    hull_indices,
    plane_fit,
    raster_patches,
    raster_to_cells,
)

#: Contacts whose normal force is below this (N) are ignored (inactive margin contacts).
MIN_CONTACT_FORCE_N = 1e-9


@dataclass(frozen=True)
class PadContacts:
    """Active contacts of one gel pad, in the pad's gel site frame.

    Attributes:
        uv_mm: ``(n, 2)`` contact positions in the gel plane (mm).
        normal_mm: ``(n,)`` contact positions along the pad normal (mm).
        normal_force: ``(n,)`` normal forces (N, positive).
        friction: ``(n,)`` sliding friction coefficients of the contacts.
        geom: ``(n,)`` ids of the other geom of each contact.
        body: ``(n,)`` ids of the body owning that geom.
        tangential_force: ``(n, 2)`` tangential force ``(f_u, f_v)`` the other geom exerts on
            the pad (N), in the gel plane.
        torsion: ``(n,)`` torsional friction torque it exerts about the pad normal (N mm; zero
            unless the contact has ``condim >= 4``).
    """

    uv_mm: NDArray[np.float64]
    normal_mm: NDArray[np.float64]
    normal_force: NDArray[np.float64]
    friction: NDArray[np.float64]
    geom: NDArray[np.int64]
    body: NDArray[np.int64]
    tangential_force: NDArray[np.float64]
    torsion: NDArray[np.float64]

    @property
    def count(self) -> int:
        """Number of contacts."""
        return int(self.normal_force.shape[0])

    @classmethod
    def empty(cls) -> PadContacts:
        """A contact set with no contacts."""
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(np.zeros((0, 2)), z, z, z, zi, zi, np.zeros((0, 2)), z)


def read_pad_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pad_geoms: tuple[int, ...],
    sites: tuple[int, ...],
) -> list[PadContacts]:
    """All active contacts of each pad geom, expressed in the frame of its gel site.

    Requires ``data`` to hold a current constraint solution (after ``mj_step`` or
    ``mj_forward``). To read the same pads every step, build a :class:`PadContactReader` once.

    Args:
        model: The MuJoCo model.
        data: The MuJoCo data.
        pad_geoms: Geom ids of the gel pads.
        sites: Site ids of their gel frames (x = u, y = v, z = inward normal), same order.

    Returns:
        One :class:`PadContacts` per pad; forces below :data:`MIN_CONTACT_FORCE_N` are dropped.
    """
    return PadContactReader(model, pad_geoms, sites)(data)


class PadContactReader:
    """Reads the contacts of fixed pad geoms every step (:func:`read_pad_contacts`, cached).

    The geom-to-pad lookup is built once, and all pads are read with one set of array
    operations over the contact list.

    Args:
        model: The MuJoCo model.
        pad_geoms: Geom ids of the gel pads (distinct).
        sites: Site ids of their gel frames, same order.

    Example:
        >>> from gromp_envs.tactile.scene import PressScene
        >>> scene = PressScene()
        >>> scene.step(20)
        >>> m = scene.model
        >>> reader = PadContactReader(m, (m.geom("left_pad").id, m.geom("right_pad").id),
        ...                           (m.site("left_gel").id, m.site("right_gel").id))
        >>> [round(float(c.normal_force.sum()), 2) for c in reader(scene.data)]
        [10.0, 10.0]
    """

    def __init__(
        self, model: mujoco.MjModel, pad_geoms: tuple[int, ...], sites: tuple[int, ...]
    ) -> None:
        if len(pad_geoms) != len(sites):
            raise ValueError(f"need one site per pad geom, got {len(pad_geoms)} and {len(sites)}")
        pads = [int(g) for g in pad_geoms]
        if len(set(pads)) != len(pads):
            raise ValueError(f"pad geoms must be distinct, got {pads}")
        if not 1 <= len(pads) <= 16:
            raise ValueError(f"need 1 to 16 pads, got {len(pads)}")
        for g in pads:
            if not 0 <= g < model.ngeom:
                raise ValueError(f"geom id {g} out of range (model has {model.ngeom} geoms)")
        self.model = model
        self.pad_geoms = tuple(pads)
        self.sites = tuple(int(s) for s in sites)
        #: Site id of each pad, the pad index of every geom (-1: not a pad), each geom's body.
        self.site_index = np.array(self.sites, dtype=np.int64)
        self.pad_of_geom = np.full(model.ngeom, -1, dtype=np.int64)
        self.pad_of_geom[pads] = np.arange(len(pads))
        self.geom_bodyid = model.geom_bodyid.astype(np.int64)

    def contact_inputs(self, data: mujoco.MjData) -> tuple:
        """The contact list and pad lookups as the compiled kernels take them:
        ``(contacts, efc_force, elliptic, pad_of_geom, site_index, geom_bodyid, min_force)``,
        ``contacts`` being ``(geom, exclude, efc_address, dim, pos, frame, friction)``."""
        con = data.contact
        return (
            (con.geom, con.exclude, con.efc_address, con.dim, con.pos, con.frame, con.friction),
            data.efc_force,
            bool(self.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC),
            self.pad_of_geom,
            self.site_index,
            self.geom_bodyid,
            MIN_CONTACT_FORCE_N,
        )

    def __call__(self, data: mujoco.MjData) -> list[PadContacts]:
        """One :class:`PadContacts` per pad, as :func:`read_pad_contacts` returns them."""
        npad = len(self.pad_geoms)
        if data.ncon == 0:
            return [PadContacts.empty() for _ in range(npad)]
        start, local, force, frict, other, body, load = gather_pad_contacts(
            *self.contact_inputs(data), data.site_xpos, data.site_xmat
        )
        out = []
        for a, b in zip(start[:-1].tolist(), start[1:].tolist()):
            if a == b:
                out.append(PadContacts.empty())
                continue
            out.append(
                PadContacts(
                    uv_mm=local[a:b, :2],
                    normal_mm=local[a:b, 2],
                    normal_force=force[a:b],
                    friction=frict[a:b],
                    geom=other[a:b],
                    body=body[a:b],
                    tangential_force=load[a:b, :2],
                    torsion=load[a:b, 2],
                )
            )
        return out


# ------------------------------------------------------------------ compiled kernels
@_jit
def _contact_wrench(efc_force, adr, dim, elliptic, friction, out):
    """Contact-frame force ``(normal, tangent 1, tangent 2, torsion)`` of one contact into
    ``out`` (as :func:`mujoco.mj_contactForce`: elliptic cones store it directly; a pyramidal
    cone stores ``2 (dim - 1)`` edge forces, summed for the normal and differenced, times the
    friction coefficient, along each friction direction)."""
    for c in range(4):
        out[c] = 0.0
    if elliptic or dim == 1:
        for c in range(min(dim, 4)):
            out[c] = efc_force[adr + c]
        return
    for e in range(2 * (dim - 1)):
        out[0] += efc_force[adr + e]
    for j in range(min(dim - 1, 3)):
        out[1 + j] = (efc_force[adr + 2 * j] - efc_force[adr + 2 * j + 1]) * friction[j]


@_jit
def gather_pad_contacts(
    contacts, efc_force, elliptic, pad_of_geom, site_ids, geom_bodyid, min_force,
    site_xpos, site_xmat,
):  # fmt: skip
    """Active contacts of every pad, grouped by pad (contact order kept within a pad).

    ``contacts`` is ``(geom, exclude, efc_address, dim, pos, frame, friction)`` of
    ``data.contact`` (:meth:`~gromp_envs.tactile.contacts.PadContactReader.contact_inputs`
    gives the arguments up to ``min_force``). A contact between two pads belongs to both.
    Returns ``(start, local, force, frict, other, body, load)``: pad ``k`` owns rows
    ``start[k]:start[k + 1]``; ``local`` is ``(m, 3)`` position in the pad's site frame (mm),
    then the normal force (N), the sliding friction, the other geom of the pair and its body,
    and ``load`` ``(m, 3)``: the tangential force ``(f_u, f_v)`` (N) the other geom exerts on
    the pad in the site frame and its torsional torque about the pad normal (N mm).
    """
    geom, exclude, efc_address, dim, pos, frame, friction = contacts
    ncon = geom.shape[0]
    npad = site_ids.shape[0]
    ngeom = pad_of_geom.shape[0]
    counts = np.zeros(npad, np.int64)
    wrench = np.zeros((ncon, 4))
    for i in range(ncon):
        g0, g1 = geom[i, 0], geom[i, 1]
        p0 = pad_of_geom[g0] if 0 <= g0 < ngeom else -1
        p1 = pad_of_geom[g1] if 0 <= g1 < ngeom else -1
        if (p0 < 0 and p1 < 0) or exclude[i] != 0 or efc_address[i] < 0:
            continue
        _contact_wrench(efc_force, efc_address[i], dim[i], elliptic, friction[i], wrench[i])
        if wrench[i, 0] > min_force:
            if p0 >= 0:
                counts[p0] += 1
            if p1 >= 0:
                counts[p1] += 1
    start = np.zeros(npad + 1, np.int64)
    for k in range(npad):
        start[k + 1] = start[k] + counts[k]
    total = start[npad]
    fill = start[:npad].copy()
    local = np.empty((total, 3))
    force = np.empty(total)
    frict = np.empty(total)
    other = np.empty(total, np.int64)
    body = np.empty(total, np.int64)
    load = np.empty((total, 3))
    fw = np.empty(3)
    for i in range(ncon):
        f = wrench[i, 0]
        if not f > min_force:
            continue
        # force and torsional torque on geom 2 (the normal points from geom 1 to geom 2)
        for w in range(3):
            fw[w] = (
                f * frame[i, w] + wrench[i, 1] * frame[i, 3 + w] + wrench[i, 2] * frame[i, 6 + w]
            )
        for side in range(2):
            g = geom[i, side]
            k = pad_of_geom[g] if 0 <= g < ngeom else -1
            if k < 0:
                continue
            sign = 1.0 if side == 1 else -1.0
            j = fill[k]
            fill[k] += 1
            s = site_ids[k]
            dx = pos[i, 0] - site_xpos[s, 0]
            dy = pos[i, 1] - site_xpos[s, 1]
            dz = pos[i, 2] - site_xpos[s, 2]
            for c in range(3):  # rel @ R, R row-major
                local[j, c] = (
                    dx * site_xmat[s, c] + dy * site_xmat[s, 3 + c] + dz * site_xmat[s, 6 + c]
                ) * 1000.0
            for c in range(2):
                load[j, c] = sign * (
                    fw[0] * site_xmat[s, c]
                    + fw[1] * site_xmat[s, 3 + c]
                    + fw[2] * site_xmat[s, 6 + c]
                )
            n_dot = (
                frame[i, 0] * site_xmat[s, 2]
                + frame[i, 1] * site_xmat[s, 5]
                + frame[i, 2] * site_xmat[s, 8]
            )
            load[j, 2] = sign * wrench[i, 3] * n_dot * 1000.0
            o = geom[i, 1 - side]
            force[j] = f
            frict[j] = friction[i, 0]
            other[j] = o
            body[j] = geom_bodyid[o] if o >= 0 else -1
    return start, local, force, frict, other, body, load
