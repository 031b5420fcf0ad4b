"""Numba kernels of the adaptive sphere fill: greedy gains and the two-sided surface-deviation loss with its gradient.

Contiguous float64 arrays and scalars only; the orchestration lives in
:mod:`gingercal.shape.fill_adaptive`; the slow NumPy oracles are in
``tests/test_fill.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from gingercal.numba_config import NJIT, NJIT_ALLOC, NJIT_PARALLEL


@njit(**NJIT_PARALLEL)
def _greedy_gains(cc, cr, P, cur, out):
    """Decrease of sum_s |gap_s| if candidate sphere m were added, for every candidate.

    cc (M, 3), cr (M,) candidate centres and radii; P (S, 3) surface samples;
    cur (S,) current gap min_i(|p_s - c_i| - r_i) (a cap for none); out (M,).
    """
    S = P.shape[0]
    for m in prange(cc.shape[0]):
        g = 0.0
        x = cc[m, 0]
        y = cc[m, 1]
        z = cc[m, 2]
        r = cr[m]
        for s in range(S):
            dx = P[s, 0] - x
            dy = P[s, 1] - y
            dz = P[s, 2] - z
            d = np.sqrt(dx * dx + dy * dy + dz * dz) - r
            c = cur[s]
            if d < c:
                g += abs(c) - abs(d)
        out[m] = g


@njit(**NJIT)
def _greedy_gains_subset(cc, cr, P, cur, which, out):
    """Like :func:`_greedy_gains` for the candidates ``which`` (k,) only; out (k,)."""
    S = P.shape[0]
    for q in range(which.shape[0]):
        m = which[q]
        g = 0.0
        for s in range(S):
            dx = P[s, 0] - cc[m, 0]
            dy = P[s, 1] - cc[m, 1]
            dz = P[s, 2] - cc[m, 2]
            d = np.sqrt(dx * dx + dy * dy + dz * dz) - cr[m]
            c = cur[s]
            if d < c:
                g += abs(c) - abs(d)
        out[q] = g


@njit(**NJIT)
def _trilinear(grid, ox, oy, oz, h, x, y, z):
    """Value and gradient of a trilinearly interpolated grid (node values at o + i h), clamped at the edges."""
    nx, ny, nz = grid.shape
    fx = (x - ox) / h
    fy = (y - oy) / h
    fz = (z - oz) / h
    fx = min(max(fx, 0.0), nx - 1.000001)
    fy = min(max(fy, 0.0), ny - 1.000001)
    fz = min(max(fz, 0.0), nz - 1.000001)
    i = int(fx)
    j = int(fy)
    k = int(fz)
    tx = fx - i
    ty = fy - j
    tz = fz - k
    c000 = grid[i, j, k]; c100 = grid[i + 1, j, k]; c010 = grid[i, j + 1, k]; c110 = grid[i + 1, j + 1, k]
    c001 = grid[i, j, k + 1]; c101 = grid[i + 1, j, k + 1]; c011 = grid[i, j + 1, k + 1]; c111 = grid[i + 1, j + 1, k + 1]
    c00 = c000 * (1 - tx) + c100 * tx
    c10 = c010 * (1 - tx) + c110 * tx
    c01 = c001 * (1 - tx) + c101 * tx
    c11 = c011 * (1 - tx) + c111 * tx
    c0 = c00 * (1 - ty) + c10 * ty
    c1 = c01 * (1 - ty) + c11 * ty
    v = c0 * (1 - tz) + c1 * tz
    gz = (c1 - c0) / h
    gy = ((c10 - c00) * (1 - tz) + (c11 - c01) * tz) / h
    d00 = c100 - c000; d10 = c110 - c010; d01 = c101 - c001; d11 = c111 - c011
    gx = ((d00 * (1 - ty) + d10 * ty) * (1 - tz) + (d01 * (1 - ty) + d11 * ty) * tz) / h
    return v, gx, gy, gz


@njit(**NJIT)
def _trilinear_many(grid, ox, oy, oz, h, pts, out):
    """out[k] = trilinear value of ``grid`` at pts[k] (see :func:`_trilinear`)."""
    for k in range(pts.shape[0]):
        v, _, _, _ = _trilinear(grid, ox, oy, oz, h, pts[k, 0], pts[k, 1], pts[k, 2])
        out[k] = v


@njit(**NJIT)
def _trilinear_grad_many(grid, ox, oy, oz, h, pts, out, grad):
    """out[k], grad[k] = trilinear value and gradient of ``grid`` at pts[k]."""
    for k in range(pts.shape[0]):
        v, gx, gy, gz = _trilinear(grid, ox, oy, oz, h, pts[k, 0], pts[k, 1], pts[k, 2])
        out[k] = v
        grad[k, 0] = gx
        grad[k, 1] = gy
        grad[k, 2] = gz


@njit(**NJIT_ALLOC)
def _deviation_loss(c, r, P, dirs, grid, ox, oy, oz, h, eps, vol_target, area, w_vol, grad_c, grad_r, stats):
    """Two-sided surface deviation of a sphere clump, smoothed, and its gradient.

    Loss = 0.5 * (A + B) + w_vol * |V - vol_target| / area where
    A = mean over surface samples P of |min_i(|p - c_i| - r_i)| (mesh -> clump), and
    B = area-weighted mean over the exposed points c_i + r_i u_k of |sdf(q)| (clump -> mesh),
    sdf the mesh's signed distance grid, and V the union's volume by the divergence theorem
    over the same exposed points (each standing for 4 pi r_i^2 / K of area); dividing the
    volume error by the mesh's area makes it a length, the mean thickness missing or extra.
    |x| is smoothed as sqrt(x^2 + eps^2).
    grad_c (n, 3), grad_r (n,) are overwritten; stats (4,) receives the unsmoothed
    means A and B, the exposed weight and the largest protrusion (max -sdf over exposed points).
    Returns the smoothed loss.
    """
    n = c.shape[0]
    S = P.shape[0]
    K = dirs.shape[0]
    for i in range(n):
        grad_c[i, 0] = 0.0
        grad_c[i, 1] = 0.0
        grad_c[i, 2] = 0.0
        grad_r[i] = 0.0
    la = 0.0
    raw_a = 0.0
    for s in range(S):
        best = np.inf
        bi = 0
        for i in range(n):
            dx = P[s, 0] - c[i, 0]
            dy = P[s, 1] - c[i, 1]
            dz = P[s, 2] - c[i, 2]
            d = np.sqrt(dx * dx + dy * dy + dz * dz) - r[i]
            if d < best:
                best = d
                bi = i
        a = np.sqrt(best * best + eps * eps)
        la += a
        raw_a += abs(best)
        dx = P[s, 0] - c[bi, 0]
        dy = P[s, 1] - c[bi, 1]
        dz = P[s, 2] - c[bi, 2]
        nrm = np.sqrt(dx * dx + dy * dy + dz * dz) + 1e-300
        g = best / a / S * 0.5
        grad_c[bi, 0] -= g * dx / nrm
        grad_c[bi, 1] -= g * dy / nrm
        grad_c[bi, 2] -= g * dz / nrm
        grad_r[bi] -= g
    # term B: gradient collected apart, since it is divided by the exposed weight W
    gbc = np.zeros((n, 3))
    gbr = np.zeros(n)
    cnt = np.zeros(n)
    gvc = np.zeros((n, 3))
    gvr = np.zeros(n)
    vol = 0.0
    lb = 0.0
    raw_b = 0.0
    W = 0.0
    prot = -np.inf
    for i in range(n):
        w = r[i] * r[i]
        for k in range(K):
            qx = c[i, 0] + r[i] * dirs[k, 0]
            qy = c[i, 1] + r[i] * dirs[k, 1]
            qz = c[i, 2] + r[i] * dirs[k, 2]
            hidden = False
            for j in range(n):
                if j == i:
                    continue
                ex = qx - c[j, 0]
                ey = qy - c[j, 1]
                ez = qz - c[j, 2]
                if ex * ex + ey * ey + ez * ez < r[j] * r[j]:
                    hidden = True
                    break
            if hidden:
                continue
            cnt[i] += 1.0
            W += w
            dA = 4.0 * np.pi * w / K
            vol += dA * (c[i, 0] * dirs[k, 0] + c[i, 1] * dirs[k, 1] + c[i, 2] * dirs[k, 2] + r[i]) / 3.0
            gvr[i] += dA
            gvc[i, 0] += dA * dirs[k, 0]
            gvc[i, 1] += dA * dirs[k, 1]
            gvc[i, 2] += dA * dirs[k, 2]
            v, gx, gy, gz = _trilinear(grid, ox, oy, oz, h, qx, qy, qz)
            a = np.sqrt(v * v + eps * eps)
            lb += w * a
            raw_b += w * abs(v)
            if -v > prot:
                prot = -v
            gs = w * v / a
            gbc[i, 0] += gs * gx
            gbc[i, 1] += gs * gy
            gbc[i, 2] += gs * gz
            gbr[i] += gs * (gx * dirs[k, 0] + gy * dirs[k, 1] + gz * dirs[k, 2]) + 2.0 * r[i] * a
    if W > 0:
        lb /= W
        raw_b /= W
        for i in range(n):
            grad_c[i, 0] += 0.5 * gbc[i, 0] / W
            grad_c[i, 1] += 0.5 * gbc[i, 1] / W
            grad_c[i, 2] += 0.5 * gbc[i, 2] / W
            # B = sum(w a) / sum(w): the weight r_i^2 enters both, exposed set held fixed
            grad_r[i] += 0.5 * (gbr[i] - 2.0 * r[i] * cnt[i] * lb) / W
    # volume term: dV/dr_i is sphere i's exposed area, dV/dc_i its area-weighted outward normal
    dv = vol - vol_target
    ev = eps * area
    av = np.sqrt(dv * dv + ev * ev)
    gv = w_vol * dv / av / area
    for i in range(n):
        grad_c[i, 0] += gv * gvc[i, 0]
        grad_c[i, 1] += gv * gvc[i, 1]
        grad_c[i, 2] += gv * gvc[i, 2]
        grad_r[i] += gv * gvr[i]
    stats[0] = raw_a / S
    stats[1] = raw_b
    stats[2] = W
    stats[3] = prot
    stats[4] = vol
    return 0.5 * (la / S + lb) + w_vol * av / area
