"""Elastic energy stored in the contacts (for the energy bookkeeping; not called every step)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gingercal.dem.kernels.forces import _mesh_duplicate, wall_contact_geometry
from gingercal.dem.kernels.wall_geometry import SPHERE, TRIANGLE
from gingercal.numba_config import NJIT, NJIT_ALLOC


@njit(**NJIT_ALLOC)
def elastic_energy(sx, sr, smat, sclump, cmass, cinertia, cpos, row_start, pair_j, ht, hr, wall_start, wall_k, wht,
                   whr, wall_type, wall_body, wall_mat, wall_geom, body_rot, body_pivot0, body_pivot, E_star, G_star,
                   mu_r, cohesion, rolling_hist):
    """(4,) float64 J: Hertz normal 8/15 E* sqrt(R*) δ^{5/2}, Mindlin ½ S_t |ξ|², rolling spring ½ |M|² / k_r,
    and the potential energy of the linear cohesion, −½ k_c π R* δ² (<= 0; its force −k_c π R* δ is
    the derivative, so the cohesive work is exactly the change of this term)."""
    out = np.zeros(4)
    m = sx.shape[0]
    for i in range(m):
        for p in range(row_start[i], row_start[i + 1]):
            j = pair_j[p]
            dx = sx[j, 0] - sx[i, 0]
            dy = sx[j, 1] - sx[i, 1]
            dz = sx[j, 2] - sx[i, 2]
            delta = sr[i] + sr[j] - math.sqrt(dx * dx + dy * dy + dz * dz)
            if delta <= 0.0:
                continue
            Rs = sr[i] * sr[j] / (sr[i] + sr[j])
            _accumulate(out, delta, Rs, E_star[smat[i], smat[j]], G_star[smat[i], smat[j]], mu_r[smat[i], smat[j]],
                        ht, hr, p, rolling_hist)
            out[3] -= 0.5 * cohesion[smat[i], smat[j]] * math.pi * Rs * delta * delta
        for q in range(wall_start[i], wall_start[i + 1]):
            w = wall_k[q]
            hit, gap, n0, n1, n2, feat = wall_contact_geometry(w, sx[i, 0], sx[i, 1], sx[i, 2], sr[i], wall_type,
                                                               wall_body, wall_geom, body_rot, body_pivot0, body_pivot)
            if not hit:
                continue
            if wall_type[w] == TRIANGLE and feat != 0 and _mesh_duplicate(
                    q, i, sx, sr, wall_start, wall_k, wall_type, wall_body, wall_geom, body_rot, body_pivot0,
                    body_pivot, gap, n0, n1, n2):
                continue
            mi = smat[i]
            mj = wall_mat[w]
            Rs = sr[i]
            if wall_type[w] == SPHERE:
                Rs = sr[i] * wall_geom[w, 3] / (sr[i] + wall_geom[w, 3])
            _accumulate(out, sr[i] - gap, Rs, E_star[mi, mj], G_star[mi, mj], mu_r[mi, mj], wht, whr, q,
                        rolling_hist)
            out[3] -= 0.5 * cohesion[mi, mj] * math.pi * Rs * (sr[i] - gap) * (sr[i] - gap)
    return out


@njit(**NJIT)
def _accumulate(out, delta, Rs, Es, Gs, mur, ht, hr, p, rolling_hist):
    sq = math.sqrt(Rs * delta)
    out[0] += 8.0 / 15.0 * Es * sq * delta * delta
    St = 8.0 * Gs * sq
    out[1] += 0.5 * St * (ht[p, 0] ** 2 + ht[p, 1] ** 2 + ht[p, 2] ** 2)
    if rolling_hist and mur > 0.0:
        kr = 2.25 * 2.0 * Es * sq * mur * mur * Rs * Rs
        out[2] += 0.5 * (hr[p, 0] ** 2 + hr[p, 1] ** 2 + hr[p, 2] ** 2) / kr
