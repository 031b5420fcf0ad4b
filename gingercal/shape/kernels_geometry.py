"""Numba kernels of mesh and sphere-union geometry: point-in-mesh parity, point-triangle distance, union distance.

Kernels take contiguous float64/int64 arrays and scalars only and allocate
nothing that outlives the call; the wrappers in :mod:`gingercal.shape.geometry`
validate, build the acceleration structures and call them.  Each kernel has a
slow NumPy oracle in ``tests/test_fill.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from gingercal.dem.kernels.wall_geometry import triangle_closest
from gingercal.numba_config import NJIT, NJIT_PARALLEL


@njit(**NJIT)
def _bin_triangles_count(tri_lo, tri_hi, x0, y0, cell, nbx, nby, counts):
    # counts[b] += 1 for every xy bin a triangle's bbox overlaps (first pass of a CSR build).
    for t in range(tri_lo.shape[0]):
        i0 = max(0, min(nbx - 1, int((tri_lo[t, 0] - x0) / cell)))
        i1 = max(0, min(nbx - 1, int((tri_hi[t, 0] - x0) / cell)))
        j0 = max(0, min(nby - 1, int((tri_lo[t, 1] - y0) / cell)))
        j1 = max(0, min(nby - 1, int((tri_hi[t, 1] - y0) / cell)))
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                counts[i * nby + j] += 1


@njit(**NJIT)
def _bin_triangles_fill(tri_lo, tri_hi, x0, y0, cell, nbx, nby, starts, fill, items):
    # Second pass: write triangle ids into their bins; ``fill`` is a per-bin cursor.
    for t in range(tri_lo.shape[0]):
        i0 = max(0, min(nbx - 1, int((tri_lo[t, 0] - x0) / cell)))
        i1 = max(0, min(nbx - 1, int((tri_hi[t, 0] - x0) / cell)))
        j0 = max(0, min(nby - 1, int((tri_lo[t, 1] - y0) / cell)))
        j1 = max(0, min(nby - 1, int((tri_hi[t, 1] - y0) / cell)))
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                b = i * nby + j
                items[starts[b] + fill[b]] = t
                fill[b] += 1


@njit(**NJIT_PARALLEL)
def _points_inside(points, tri, x0, y0, cell, nbx, nby, starts, items, out):
    """Parity of crossings of the +z ray from each point with the triangles of its xy bin.

    points (P, 3), tri (F, 3, 3) float64; starts (nbx*nby + 1,), items int64 CSR of bins;
    out (P,) uint8: 1 inside, 0 outside.  Exact for points in general position
    (not on a vertex or edge of the xy projection).
    """
    for k in prange(points.shape[0]):
        px = points[k, 0]
        py = points[k, 1]
        pz = points[k, 2]
        i = int((px - x0) / cell)
        j = int((py - y0) / cell)
        if i < 0 or j < 0 or i >= nbx or j >= nby:
            out[k] = 0
            continue
        b = i * nby + j
        n = 0
        for m in range(starts[b], starts[b + 1]):
            t = items[m]
            ax = tri[t, 0, 0]
            ay = tri[t, 0, 1]
            bx = tri[t, 1, 0]
            by = tri[t, 1, 1]
            cx = tri[t, 2, 0]
            cy = tri[t, 2, 1]
            d = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
            if d == 0.0:
                continue  # triangle seen edge-on from +z: no crossing
            l1 = ((by - cy) * (px - cx) + (cx - bx) * (py - cy)) / d
            l2 = ((cy - ay) * (px - cx) + (ax - cx) * (py - cy)) / d
            l3 = 1.0 - l1 - l2
            if l1 < 0.0 or l2 < 0.0 or l3 < 0.0:
                continue
            z = l1 * tri[t, 0, 2] + l2 * tri[t, 1, 2] + l3 * tri[t, 2, 2]
            if z > pz:
                n += 1
        out[k] = n & 1


@njit(**NJIT)
def _point_triangle_dist2(px, py, pz, tri, t):
    # squared distance from a point to triangle t (the walls' closest-point routine, Ericson 5.1.5)
    ax = tri[t, 0, 0]; ay = tri[t, 0, 1]; az = tri[t, 0, 2]
    bx = tri[t, 1, 0]; by = tri[t, 1, 1]; bz = tri[t, 1, 2]
    cx = tri[t, 2, 0]; cy = tri[t, 2, 1]; cz = tri[t, 2, 2]
    u, v, _ = triangle_closest(ax, ay, az, bx, by, bz, cx, cy, cz, px, py, pz)
    qx = ax + u * (bx - ax) + v * (cx - ax) - px
    qy = ay + u * (by - ay) + v * (cy - ay) - py
    qz = az + u * (bz - az) + v * (cz - az) - pz
    return qx * qx + qy * qy + qz * qz


@njit(**NJIT_PARALLEL)
def _union_sdf_sorted(points, cx_sorted, centres, radii, rmax, out, arg):
    """Signed distance bound min_i(|p - c_i| - r_i) of each point to a union of spheres.

    ``centres``/``radii`` sorted by x, ``cx_sorted`` their x; the scan walks outward from
    the point's x and stops once |dx| - rmax cannot beat the best: exact, not approximate.
    out (P,) float64 m; arg (P,) int64 index (in sorted order) of the minimising sphere.
    """
    n = centres.shape[0]
    for k in prange(points.shape[0]):
        px = points[k, 0]
        py = points[k, 1]
        pz = points[k, 2]
        start = np.searchsorted(cx_sorted, px)
        best = np.inf
        besti = -1
        i = start
        while i < n:
            dx = centres[i, 0] - px
            if dx - rmax > best:
                break
            dy = centres[i, 1] - py
            dz = centres[i, 2] - pz
            d = np.sqrt(dx * dx + dy * dy + dz * dz) - radii[i]
            if d < best:
                best = d
                besti = i
            i += 1
        i = start - 1
        while i >= 0:
            dx = px - centres[i, 0]
            if dx - rmax > best:
                break
            dy = centres[i, 1] - py
            dz = centres[i, 2] - pz
            d = np.sqrt(dx * dx + dy * dy + dz * dz) - radii[i]
            if d < best:
                best = d
                besti = i
            i -= 1
        out[k] = best
        arg[k] = besti


@njit(**NJIT_PARALLEL)
def _exposed(points, owner, cx_sorted, centres, radii, rmax, rel, out):
    """out[k] = 1 unless points[k] lies strictly inside a sphere other than ``owner[k]``.

    Spheres sorted by x as in :func:`_union_sdf_sorted`; "strictly" means
    |q - c_j| < r_j (1 - rel), so that the seams between spheres count as exposed.
    """
    n = centres.shape[0]
    for k in prange(points.shape[0]):
        px = points[k, 0]
        py = points[k, 1]
        pz = points[k, 2]
        lo = np.searchsorted(cx_sorted, px - rmax)
        hi = np.searchsorted(cx_sorted, px + rmax, side="right")
        ok = 1
        for i in range(lo, min(hi, n)):
            if i == owner[k]:
                continue
            dx = centres[i, 0] - px
            dy = centres[i, 1] - py
            dz = centres[i, 2] - pz
            rr = radii[i] * (1.0 - rel)
            if dx * dx + dy * dy + dz * dz < rr * rr:
                ok = 0
                break
        out[k] = ok


@njit(**NJIT)
def _bin3_count(tri_lo, tri_hi, o, cell, dims, counts):
    # counts[b] += 1 for every 3D cell a triangle's bounding box overlaps (first pass of a CSR build).
    nx, ny, nz = dims[0], dims[1], dims[2]
    for t in range(tri_lo.shape[0]):
        i0 = max(0, min(nx - 1, int((tri_lo[t, 0] - o[0]) / cell)))
        i1 = max(0, min(nx - 1, int((tri_hi[t, 0] - o[0]) / cell)))
        j0 = max(0, min(ny - 1, int((tri_lo[t, 1] - o[1]) / cell)))
        j1 = max(0, min(ny - 1, int((tri_hi[t, 1] - o[1]) / cell)))
        k0 = max(0, min(nz - 1, int((tri_lo[t, 2] - o[2]) / cell)))
        k1 = max(0, min(nz - 1, int((tri_hi[t, 2] - o[2]) / cell)))
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    counts[(i * ny + j) * nz + k] += 1


@njit(**NJIT)
def _bin3_fill(tri_lo, tri_hi, o, cell, dims, starts, fill, items):
    # Second pass: triangle ids into their cells; ``fill`` is a per-cell cursor.
    nx, ny, nz = dims[0], dims[1], dims[2]
    for t in range(tri_lo.shape[0]):
        i0 = max(0, min(nx - 1, int((tri_lo[t, 0] - o[0]) / cell)))
        i1 = max(0, min(nx - 1, int((tri_hi[t, 0] - o[0]) / cell)))
        j0 = max(0, min(ny - 1, int((tri_lo[t, 1] - o[1]) / cell)))
        j1 = max(0, min(ny - 1, int((tri_hi[t, 1] - o[1]) / cell)))
        k0 = max(0, min(nz - 1, int((tri_lo[t, 2] - o[2]) / cell)))
        k1 = max(0, min(nz - 1, int((tri_hi[t, 2] - o[2]) / cell)))
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    b = (i * ny + j) * nz + k
                    items[starts[b] + fill[b]] = t
                    fill[b] += 1


@njit(**NJIT_PARALLEL)
def _grid_min_dist(points, tri, o, cell, dims, starts, items, out):
    """Exact distance from each point to the nearest triangle, by shells of cells of a 3D bin grid.

    Cells at Chebyshev ring R + 1 around the point's (clamped) cell are at least
    R * cell away, so the search stops once that bound exceeds the best distance.
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    rmax = max(nx, max(ny, nz))
    for q in prange(points.shape[0]):
        px = points[q, 0]
        py = points[q, 1]
        pz = points[q, 2]
        ci = max(0, min(nx - 1, int(np.floor((px - o[0]) / cell))))
        cj = max(0, min(ny - 1, int(np.floor((py - o[1]) / cell))))
        ck = max(0, min(nz - 1, int(np.floor((pz - o[2]) / cell))))
        best = np.inf
        for ring in range(rmax + 1):
            if ring >= 1 and (ring - 1) * cell > np.sqrt(best):
                break
            for i in range(ci - ring, ci + ring + 1):
                if i < 0 or i >= nx:
                    continue
                for j in range(cj - ring, cj + ring + 1):
                    if j < 0 or j >= ny:
                        continue
                    on_face = i == ci - ring or i == ci + ring or j == cj - ring or j == cj + ring
                    if on_face:
                        k = ck - ring
                        while k <= ck + ring:
                            if 0 <= k < nz:
                                b = (i * ny + j) * nz + k
                                for m in range(starts[b], starts[b + 1]):
                                    d2 = _point_triangle_dist2(px, py, pz, tri, items[m])
                                    if d2 < best:
                                        best = d2
                            k += 1
                    else:
                        for k in (ck - ring, ck + ring):
                            if 0 <= k < nz:
                                b = (i * ny + j) * nz + k
                                for m in range(starts[b], starts[b + 1]):
                                    d2 = _point_triangle_dist2(px, py, pz, tri, items[m])
                                    if d2 < best:
                                        best = d2
        out[q] = np.sqrt(best)
