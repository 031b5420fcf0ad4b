"""Numba kernel of the clump insertion factory: random sequential addition on a linked-cell grid."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gingercal.numba_config import NJIT, NJIT_ALLOC

#: Region kinds understood by the kernel (parameters in ``region``).
CYLINDER = 0  # region = (cx, cy, radius, z_min, z_max, unused)
BOX = 1  # region = (x_min, y_min, z_min, x_max, y_max, z_max)


@njit(**NJIT)
def _inside(kind, region, x, y, z, r, gap):  # pragma: no cover - compiled
    """True when a sphere lies inside the region with at least ``gap`` of clearance to every wall."""
    if kind == 0:
        lim = region[2] - r - gap
        if lim <= 0.0:
            return False
        dx = x - region[0]
        dy = y - region[1]
        if dx * dx + dy * dy > lim * lim:
            return False
        return (z - r - gap >= region[3]) and (z + r + gap <= region[4])
    return (x - r - gap >= region[0] and x + r + gap <= region[3]
            and y - r - gap >= region[1] and y + r + gap <= region[4]
            and z - r - gap >= region[2] and z + r + gap <= region[5])


@njit(**NJIT_ALLOC)
def _insert_batch(cand_pos, cand_rot, k_start, seq_tpl, seq_scale, state,
                  tpl_centres, tpl_radii, tpl_start, kind, region, gap,
                  grid_lo, cell, dims, head, nxt, sph_c, sph_r, out_pos, out_k, max_failures
                  ):  # pragma: no cover - compiled
    """Try candidate poses in order, accepting each that overlaps nothing and stays inside the region.

    Parameters
    ----------
    cand_pos : (K, 3) float64, m
        Candidate positions of the clump's body origin.
    cand_rot : (K, 3, 3) float64
        Candidate rotation matrices, body -> world.
    k_start : int
        First candidate to try.
    seq_tpl : (L,) int64, seq_scale : (L,) float64
        Template index and size factor of each slot; a slot keeps its template
        and size until it is placed (so mixing fractions hold exactly).
    state : (3,) int64
        ``[next slot, spheres stored, consecutive failures]``, updated in place.
    tpl_centres : (M, 3) float64, m ; tpl_radii : (M,) float64, m
        Every template's spheres, concatenated; template t owns rows
        ``tpl_start[t]:tpl_start[t + 1]``.
    kind : int ; region : (6,) float64 ; gap : float, m
        Region (see :data:`CYLINDER`, :data:`BOX`) and the clearance kept to walls and other clumps.
    grid_lo : (3,) float64, m ; cell : float, m ; dims : (3,) int64
        Linked-cell grid over the region's bounding box; ``cell`` is at least the
        largest sphere diameter plus ``gap``, so overlapping spheres are in
        neighbouring cells.
    head : (nx*ny*nz,) int64 ; nxt : (cap,) int64
        Linked lists of the stored spheres per cell (-1 ends a list), updated in place.
    sph_c : (cap, 3) float64 ; sph_r : (cap,) float64
        Stored spheres, updated in place.
    out_pos : (L, 3) float64 ; out_k : (L,) int64
        Position and candidate index of each slot placed.
    max_failures : int
        Stop after this many consecutive rejected candidates.

    Returns
    -------
    int
        Index of the next untried candidate.  The kernel also returns early when
        every slot is placed, when the failure limit is hit, or when the next
        clump would not fit in the sphere storage (the caller grows it).
    """
    L = seq_tpl.shape[0]
    K = cand_pos.shape[0]
    cap = sph_r.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    mmax = 0
    for t in range(tpl_start.shape[0] - 1):
        if tpl_start[t + 1] - tpl_start[t] > mmax:
            mmax = tpl_start[t + 1] - tpl_start[t]
    wc = np.empty((mmax, 3))
    wr = np.empty(mmax)
    k = k_start
    while k < K:
        slot = state[0]
        if slot >= L or state[2] >= max_failures:
            break
        t = seq_tpl[slot]
        s = seq_scale[slot]
        a, b = tpl_start[t], tpl_start[t + 1]
        m = b - a
        if state[1] + m > cap:
            break
        R = cand_rot[k]
        px, py, pz = cand_pos[k, 0], cand_pos[k, 1], cand_pos[k, 2]
        ok = True
        for i in range(m):
            bx, by, bz = tpl_centres[a + i, 0], tpl_centres[a + i, 1], tpl_centres[a + i, 2]
            x = px + s * (R[0, 0] * bx + R[0, 1] * by + R[0, 2] * bz)
            y = py + s * (R[1, 0] * bx + R[1, 1] * by + R[1, 2] * bz)
            z = pz + s * (R[2, 0] * bx + R[2, 1] * by + R[2, 2] * bz)
            r = s * tpl_radii[a + i]
            if not _inside(kind, region, x, y, z, r, gap):
                ok = False
                break
            wc[i, 0] = x
            wc[i, 1] = y
            wc[i, 2] = z
            wr[i] = r
        if ok:
            for i in range(m):
                ix = min(max(int(math.floor((wc[i, 0] - grid_lo[0]) / cell)), 0), nx - 1)
                iy = min(max(int(math.floor((wc[i, 1] - grid_lo[1]) / cell)), 0), ny - 1)
                iz = min(max(int(math.floor((wc[i, 2] - grid_lo[2]) / cell)), 0), nz - 1)
                for jx in range(max(ix - 1, 0), min(ix + 2, nx)):
                    for jy in range(max(iy - 1, 0), min(iy + 2, ny)):
                        for jz in range(max(iz - 1, 0), min(iz + 2, nz)):
                            j = head[(jx * ny + jy) * nz + jz]
                            while j >= 0:
                                dx = wc[i, 0] - sph_c[j, 0]
                                dy = wc[i, 1] - sph_c[j, 1]
                                dz = wc[i, 2] - sph_c[j, 2]
                                lim = wr[i] + sph_r[j] + gap
                                if dx * dx + dy * dy + dz * dz < lim * lim:
                                    ok = False
                                    break
                                j = nxt[j]
                            if not ok:
                                break
                        if not ok:
                            break
                    if not ok:
                        break
                if not ok:
                    break
        if ok:
            n0 = state[1]
            for i in range(m):
                q = n0 + i
                sph_c[q, 0] = wc[i, 0]
                sph_c[q, 1] = wc[i, 1]
                sph_c[q, 2] = wc[i, 2]
                sph_r[q] = wr[i]
                ix = min(max(int(math.floor((wc[i, 0] - grid_lo[0]) / cell)), 0), nx - 1)
                iy = min(max(int(math.floor((wc[i, 1] - grid_lo[1]) / cell)), 0), ny - 1)
                iz = min(max(int(math.floor((wc[i, 2] - grid_lo[2]) / cell)), 0), nz - 1)
                c = (ix * ny + iy) * nz + iz
                nxt[q] = head[c]
                head[c] = q
            state[1] = n0 + m
            out_pos[slot, 0] = px
            out_pos[slot, 1] = py
            out_pos[slot, 2] = pz
            out_k[slot] = k
            state[0] = slot + 1
            state[2] = 0
        else:
            state[2] += 1
        k += 1
    return k
