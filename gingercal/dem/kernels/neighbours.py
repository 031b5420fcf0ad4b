"""Neighbour-search kernels: a hashed cell list, the Verlet pair list (CSR, sorted rows) and wall candidates.

Pairs are kept as a half list: row i holds the spheres j > i of other clumps whose surfaces are
closer than the skin, sorted by j.  A rebuild looks each new pair up in the old row (binary
search), so tangential and rolling histories survive rebuilds; the transposed index (for each j,
the pair slots (i, j) in increasing i) lets the force gather run per sphere without races.
Every count pass is separate from its fill pass so that a capacity overflow is detected before
any array is touched.
"""

from __future__ import annotations

import math

from numba import njit, prange

from gingercal.dem.kernels.fmath import from_key, order_key
from gingercal.dem.kernels.wall_geometry import SPHERE, closest, to_reference
from gingercal.numba_config import NJIT, NJIT_PARALLEL


@njit(**NJIT)
def grid_setup(x, rmax, skin, cell_capacity, grid):
    """Choose the cell grid for the current positions.

    ``grid`` (7,) float64 receives lo (3), the cell size h = 2 r_max + skin, the number of cells
    (or hash buckets) and nx, ny.  When the bounding box of the spheres holds at most
    ``cell_capacity`` cells the grid is dense (nx, ny > 0; cell i0 + nx (i1 + ny i2)): the 27
    neighbour cells are then found without hashing and hold no foreign spheres.  Otherwise
    (a pile spreading over the floor, a sphere flying away) cells are hashed into a power of two
    <= ``cell_capacity`` buckets (nx = ny = 0), so the memory does not depend on the extent.
    """
    m = x.shape[0]
    lo0 = hi0 = x[0, 0]
    lo1 = hi1 = x[0, 1]
    lo2 = hi2 = x[0, 2]
    for s in range(1, m):
        lo0 = min(lo0, x[s, 0])
        lo1 = min(lo1, x[s, 1])
        lo2 = min(lo2, x[s, 2])
        hi0 = max(hi0, x[s, 0])
        hi1 = max(hi1, x[s, 1])
        hi2 = max(hi2, x[s, 2])
    h = 2.0 * rmax + skin
    grid[0] = lo0
    grid[1] = lo1
    grid[2] = lo2
    grid[3] = h
    # cell counts as floats first: a far-flying sphere must not overflow an integer product
    f0 = math.floor((hi0 - lo0) / h) + 1.0
    f1 = math.floor((hi1 - lo1) / h) + 1.0
    f2 = math.floor((hi2 - lo2) / h) + 1.0
    if f0 * f1 * f2 <= cell_capacity:
        grid[4] = f0 * f1 * f2
        grid[5] = f0
        grid[6] = f1
        return
    nb = 1
    while nb * 2 <= cell_capacity:
        nb *= 2
    grid[4] = nb
    grid[5] = 0.0
    grid[6] = 0.0


#: Bound of the stored cell coordinates (bin_spheres): they fit int32 (12 bytes a sphere less than int64).
CELL_LIMIT = float(1 << 30)


@njit(**NJIT)
def _bucket(i0, i1, i2, nb):
    # Teschner et al. (2003) spatial hash; nb is a power of two
    return ((i0 * 73856093) ^ (i1 * 19349663) ^ (i2 * 83492791)) & (nb - 1)


@njit(**NJIT)
def bin_spheres(x, grid, cell_of, cell_start, cell_list, cell_xyz):
    """Counting sort of the spheres into the cells (dense grid) or hash buckets of ``grid`` (serial, so the
    order inside a cell or bucket is by index); ``cell_xyz`` (m, 3) int32 or int64 receives each sphere's
    integer cell coordinates, clamped to +-CELL_LIMIT (a sphere flown 2^30 cells away shares its bucket with
    others as far: the scans read the stored coordinates, and the distance test rejects them)."""
    m = x.shape[0]
    nb = int(grid[4])
    h = grid[3]
    nx = int(grid[5])
    ny = int(grid[6])
    for c in range(nb + 1):
        cell_start[c] = 0
    for s in range(m):
        i0 = int(max(-CELL_LIMIT, min(CELL_LIMIT, (x[s, 0] - grid[0]) / h)))
        i1 = int(max(-CELL_LIMIT, min(CELL_LIMIT, (x[s, 1] - grid[1]) / h)))
        i2 = int(max(-CELL_LIMIT, min(CELL_LIMIT, (x[s, 2] - grid[2]) / h)))
        cell_xyz[s, 0] = i0
        cell_xyz[s, 1] = i1
        cell_xyz[s, 2] = i2
        if nx > 0:
            c = i0 + nx * (i1 + ny * i2)
        else:
            c = _bucket(i0, i1, i2, nb)
        cell_of[s] = c
        cell_start[c + 1] += 1
    for c in range(nb):
        cell_start[c + 1] += cell_start[c]
    # fill with cell_start as a running cursor, then shift it back to the bucket starts
    for s in range(m):
        c = cell_of[s]
        cell_list[cell_start[c]] = s
        cell_start[c] += 1
    for c in range(nb, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0


@njit(**NJIT, inline="always")
def _sort_row(keys, lo, hi):
    # insertion sort of keys[lo:hi] (rows are short): deterministic order and binary-searchable
    for a in range(lo + 1, hi):
        v = keys[a]
        b = a - 1
        while b >= lo and keys[b] > v:
            keys[b + 1] = keys[b]
            b -= 1
        keys[b + 1] = v


@njit(**NJIT, inline="always")
def _take(j, x, xi0, xi1, xi2, ri, r, skin, pair_j, base, k, lim, ok):
    # candidate j of the sphere at xi (radius ri): written to pair_j[base + k] (while base + k < lim)
    # and counted when ``ok`` and closer than the two radii and the skin; returns the new count.
    # Without a branch on the outcome: the slot is written either way and kept only by the count's
    # increment (the outcomes come in no order a branch predictor learns).
    dx = x[j, 0] - xi0
    dy = x[j, 1] - xi1
    dz = x[j, 2] - xi2
    cut = ri + r[j] + skin
    if base + k < lim:
        pair_j[base + k] = j
    return k + ((dx * dx + dy * dy + dz * dz < cut * cut) & ok)


@njit(**NJIT, inline="always")
def _pair_row(i, x, r, clump, skin, nb, nx, ny, nz, cell_start, cell_list, cell_xyz, pair_j, base, lim):
    # The candidates j > i of sphere i: returns their number k, writes them (unsorted) to
    # pair_j[base:base + k] where base + k < lim (lim = 0: count only).  Inlined (no call, no
    # reference counts) into the parallel two-pass scan and the serial one-pass scan.
    i0 = cell_xyz[i, 0]
    i1 = cell_xyz[i, 1]
    i2 = cell_xyz[i, 2]
    xi0 = x[i, 0]
    xi1 = x[i, 1]
    xi2 = x[i, 2]
    ri = r[i]
    ci = clump[i]
    # the spheres of a clump are consecutive: every j in (i, jlo) is of i's own clump, and only
    # candidates from jlo up are taken (S3: 10 spheres a clump)
    m = clump.shape[0]
    jlo = i + 1
    while jlo < m and clump[jlo] == ci:
        jlo += 1
    k = 0
    if nx > 0:
        # dense grid: cells a0 - 1, a0, a0 + 1 of a row are consecutive, and so are their lists in
        # cell_list, so the 27 cells are 9 runs (S2 and S3 scans 17-24 % faster than cell by cell,
        # docs/engine.md, Session 16).  A run is not sorted as a whole, and about half its spheres are
        # below jlo in no order the branch predictor can learn: every candidate is measured and its
        # index test folded into the distance test, without a branch (the slot base + k is written
        # whatever the outcome and kept only by k's increment; S2 scans 0.67x the time serial, docs/engine.md,
        # Session 28).  The same pairs in the same order.
        lo0 = max(i0 - 1, 0)
        hi0 = min(i0 + 1, nx - 1)
        for d2 in range(-1, 2):
            a2 = i2 + d2
            if a2 < 0 or a2 >= nz:
                continue
            for d1 in range(-1, 2):
                a1 = i1 + d1
                if a1 < 0 or a1 >= ny:
                    continue
                row = nx * (a1 + ny * a2)
                for q in range(cell_start[row + lo0], cell_start[row + hi0 + 1]):
                    j = cell_list[q]
                    k = _take(j, x, xi0, xi1, xi2, ri, r, skin, pair_j, base, k, lim, j >= jlo)
        return k
    # hashed grid: bucket by bucket, each scanned from its end down to jlo
    for d2 in range(-1, 2):
        a2 = i2 + d2
        for d1 in range(-1, 2):
            a1 = i1 + d1
            for d0 in range(-1, 2):
                a0 = i0 + d0
                cc = _bucket(a0, a1, a2, nb)
                q0 = cell_start[cc]
                q = cell_start[cc + 1] - 1
                while q >= q0:
                    j = cell_list[q]
                    q -= 1
                    if j < jlo:
                        break
                    if cell_xyz[j, 0] != a0 or cell_xyz[j, 1] != a1 or cell_xyz[j, 2] != a2:
                        continue
                    k = _take(j, x, xi0, xi1, xi2, ri, r, skin, pair_j, base, k, lim, True)
    return k


@njit(**NJIT, inline="always")
def _pair_row_clumps(i, x, r, clump, skin, cpos, cbr, clump_start, cc_start, cc_list, pair_j, base, lim):
    # Broad phase: the candidates j > i of sphere i are the spheres of the clumps that clump_pair_scan listed
    # for i's clump (higher index, bounding spheres closer than the skin), each clump's taken only when sphere
    # i is closer than the skin to its bounding sphere.  Same list as _pair_row's (each pair passes the same
    # final test), sorted already: the clumps come in increasing order and their spheres are consecutive.
    xi0 = x[i, 0]
    xi1 = x[i, 1]
    xi2 = x[i, 2]
    ri = r[i]
    a = clump[i]
    k = 0
    for q in range(cc_start[a], cc_start[a + 1]):
        b = cc_list[q]
        dx = cpos[b, 0] - xi0
        dy = cpos[b, 1] - xi1
        dz = cpos[b, 2] - xi2
        cut = ri + cbr[b] + skin
        if dx * dx + dy * dy + dz * dz < cut * cut:
            for j in range(clump_start[b], clump_start[b + 1]):
                k = _take(j, x, xi0, xi1, xi2, ri, r, skin, pair_j, base, k, lim, True)
    return k


@njit(**NJIT, inline="always")
def _row(i, x, r, clump, skin, nb, nx, ny, nz, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start, cc_start,
         cc_list, pair_j, base, lim):
    # the candidates of sphere i through the clumps' broad phase (cbr holds the bounding radii) or the
    # spheres' cell grid (cbr empty)
    if cbr.shape[0] > 0:
        return _pair_row_clumps(i, x, r, clump, skin, cpos, cbr, clump_start, cc_start, cc_list, pair_j, base, lim)
    return _pair_row(i, x, r, clump, skin, nb, nx, ny, nz, cell_start, cell_list, cell_xyz, pair_j, base, lim)


@njit(**NJIT)
def clump_pair_scan(cpos, cbr, cid, skin, cgrid, ccell_start, ccell_list, ccell_xyz, cc_start, cc_list):
    """Broad phase of the pair scan: for each clump, the clumps of higher index whose bounding spheres (centres
    ``cpos``, radii ``cbr``) are closer than the skin, found in the clumps' cell grid ``cgrid`` (binned by
    :func:`bin_spheres` with ``cid`` = 0, 1, ... as the clump of each) and written as a CSR list ``cc_start``,
    ``cc_list`` (rows sorted) while it fits; returns the total (serial, one pass: :func:`pair_scan_once`).

    Two spheres of clumps A and B closer than the skin mean |X_A - X_B| < R_A + R_B + skin for bounding
    spheres about any centres X, so no pair is missed (the radii are padded against round-off, Simulation).
    """
    # pair_scan_once over the clumps, each its own "clump" (cid), through their grid (cbr[:0]: no broad phase)
    return pair_scan_once(cpos, cbr, cid, skin, cgrid, ccell_start, ccell_list, ccell_xyz, cpos, cbr[:0], cid, cc_start,
                          cc_list, cc_start, cc_list)


#: Blocks of equal work that a parallel loop over the rows of a half list runs as its iterations; a
#: thread gets a contiguous run of them, so any thread count up to ~16 gets a near-equal share.
#: (numba.get_num_threads() in a kernel would be a dynamic global: no caching.)
ROW_BLOCKS = 64


@njit(**NJIT, inline="always")
def row_block(row_start, b, nb):
    """First row of block ``b`` of ``nb`` (the row count for b >= nb): contiguous blocks of rows of a CSR
    list that hold about the same work, a row costing 1 plus its entries.

    A half list stores pair (i, j) in row min(i, j), so with spheres in no spatial order row i
    holds ~(1 - i/m) of its neighbours: split by rows, the first of two threads got 78 % of the
    pairs of a settled S2 pile (benchmarks/peers.py); split by work, each gets half.
    """
    m = row_start.shape[0] - 1
    if b >= nb:
        return m
    target = (b * (row_start[m] + m)) // nb
    lo = 0
    hi = m
    while lo < hi:  # the first row i with row_start[i] + i >= target
        mid = (lo + hi) // 2
        if row_start[mid] + mid < target:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(**NJIT)
def _grid_shape(grid):
    # (number of cells or buckets, nx, ny, nz); nx = ny = nz = 0 for a hashed grid
    nb = int(grid[4])
    nx = int(grid[5])
    ny = int(grid[6])
    nz = nb // (nx * ny) if nx > 0 else 0
    return nb, nx, ny, nz


@njit(**NJIT_PARALLEL)
def pair_scan(x, r, clump, skin, grid, cell_of, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start, cc_start,
              cc_list, counts, row_start, pair_j, fill):
    """Count (``fill`` False) or write (``fill`` True, rows from ``row_start``) the candidate pairs of each sphere.

    A dense grid's 27 neighbour cells are scanned as 9 runs of three consecutive cells, each
    candidate below the end of i's clump skipped by one comparison.  Every hash bucket lists its
    spheres in increasing index, so a bucket is scanned from its end and left at the first index of
    i's own clump or below: the half list costs no test of the other half.  A bucket can hold
    spheres of several cells (collisions): a candidate is then taken only from the cell being
    scanned, so no pair is found twice.
    """
    m = x.shape[0]
    nb, nx, ny, nz = _grid_shape(grid)
    for i in prange(m):
        if fill:
            base = row_start[i]
            k = _row(i, x, r, clump, skin, nb, nx, ny, nz, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start,
                     cc_start, cc_list, pair_j, base, base + counts[i])
            _sort_row(pair_j, base, base + k)
        else:
            counts[i] = _row(i, x, r, clump, skin, nb, nx, ny, nz, cell_start, cell_list, cell_xyz, cpos, cbr,
                             clump_start, cc_start, cc_list, pair_j, 0, 0)


@njit(**NJIT)
def pair_scan_once(x, r, clump, skin, grid, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start, cc_start, cc_list,
                   row_start, pair_j):
    """Serial one-pass :func:`pair_scan`: rows written in order with a running offset; returns the total.

    Writes ``row_start`` always and ``pair_j`` only while the total fits its capacity (a larger
    total means the caller must grow the arrays and scan again).
    """
    m = x.shape[0]
    nb, nx, ny, nz = _grid_shape(grid)
    cap = pair_j.shape[0]
    total = 0
    for i in range(m):
        row_start[i] = total
        k = _row(i, x, r, clump, skin, nb, nx, ny, nz, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start,
                 cc_start, cc_list, pair_j, total, cap)
        if total + k <= cap:
            _sort_row(pair_j, total, total + k)
        total += k
    row_start[m] = total
    return total


@njit(**NJIT, inline="always")
def _arena(row_start, b, nb):
    # first scratch slot of block b in a one-pass parallel scan: 5/4 of the pairs the block's rows
    # held in the current list (row_start) plus one slot per row, blocks one after another
    i = row_block(row_start, b, nb)
    return (5 * row_start[i]) // 4 + i


@njit(**NJIT)
def arena_size(row_start):
    """Scratch slots :func:`pair_scan_arena` needs for the current list ``row_start``."""
    return _arena(row_start, ROW_BLOCKS, ROW_BLOCKS)


@njit(**NJIT_PARALLEL)
def pair_scan_arena(x, r, clump, skin, grid, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start, cc_start, cc_list,
                    counts, row_start, scratch):
    """One-pass parallel scan into per-block scratch arenas laid out by the current list ``row_start``.

    Block b (``row_block``: the current list's rows in blocks of equal work) writes the candidates
    of its rows, unsorted and row after row, to ``scratch[_arena(b):_arena(b + 1)]`` while they
    fit, and each row's count to ``counts``.  A rebuild finds nearly the pairs it found last time,
    so the arenas nearly always hold them (:func:`arenas_fit`); then the count pass of
    :func:`pair_scan` is saved and :func:`compact_arenas` moves the rows into place.
    """
    nb, nx, ny, nz = _grid_shape(grid)
    for blk in prange(ROW_BLOCKS):
        hi = _arena(row_start, blk + 1, ROW_BLOCKS)
        cur = _arena(row_start, blk, ROW_BLOCKS)
        for i in range(row_block(row_start, blk, ROW_BLOCKS), row_block(row_start, blk + 1, ROW_BLOCKS)):
            k = _row(i, x, r, clump, skin, nb, nx, ny, nz, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start,
                     cc_start, cc_list, scratch, cur, hi)
            counts[i] = k
            cur += k


@njit(**NJIT)
def arenas_fit(row_start, counts):
    """Whether every block's rows found by :func:`pair_scan_arena` fitted its arena (else: scan twice)."""
    for b in range(ROW_BLOCKS):
        need = 0
        for i in range(row_block(row_start, b, ROW_BLOCKS), row_block(row_start, b + 1, ROW_BLOCKS)):
            need += counts[i]
        if need > _arena(row_start, b + 1, ROW_BLOCKS) - _arena(row_start, b, ROW_BLOCKS):
            return False
    return True


@njit(**NJIT)
def row_owners(row_start, pair_i):
    """The row of every pair of a CSR list: ``pair_i[p] = i`` for ``row_start[i] <= p < row_start[i + 1]``.

    The vectorised pair kernel (forces.pair_forces_spheres) reads sphere i of each pair from it; the stepping loop
    writes it at the start of each call (the lists may have been renumbered or restored) and after each rebuild.
    """
    for i in range(row_start.shape[0] - 1):
        for p in range(row_start[i], row_start[i + 1]):
            pair_i[p] = i


@njit(**NJIT_PARALLEL)
def compact_arenas(old_start, scratch, row_start, pair_j):
    """Move each row from its arena (laid out by the previous list ``old_start``) to its row of the new
    list ``row_start`` in ``pair_j``, sorted: the same list as :func:`pair_scan`'s fill pass."""
    for blk in prange(ROW_BLOCKS):
        cur = _arena(old_start, blk, ROW_BLOCKS)
        for i in range(row_block(old_start, blk, ROW_BLOCKS), row_block(old_start, blk + 1, ROW_BLOCKS)):
            base = row_start[i]
            k = row_start[i + 1] - base
            for q in range(k):
                pair_j[base + q] = scratch[cur + q]
            _sort_row(pair_j, base, base + k)
            cur += k


@njit(**NJIT)
def prefix(counts, start):
    """start[0] = 0, start[i+1] = start[i] + counts[i]; returns the total."""
    start[0] = 0
    for i in range(counts.shape[0]):
        start[i + 1] = start[i] + counts[i]
    return start[counts.shape[0]]


@njit(**NJIT)
def _find(keys, lo, hi, v):
    # binary search of v in the sorted keys[lo:hi]; -1 if absent
    end = hi
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    if lo < end and keys[lo] == v:
        return lo
    return -1


@njit(**NJIT_PARALLEL)
def carry_history(row_start, keys, old_start, old_keys, old_nrows, old_ht, old_hr, ht, hr, rolling_hist):
    """Copy the histories of the pairs (or wall contacts) that survive a rebuild; zero the new ones.

    ``ht`` has 3 columns (tangential ξ, m) or 4 (and the approach speed at first overlap, m/s).
    """
    wide = ht.shape[1] > 3
    for blk in prange(ROW_BLOCKS):  # blocks of equal work (row_block)
        for i in range(row_block(row_start, blk, ROW_BLOCKS), row_block(row_start, blk + 1, ROW_BLOCKS)):
            for p in range(row_start[i], row_start[i + 1]):
                q = -1
                if i < old_nrows:
                    lo = old_start[i]
                    hi = old_start[i + 1]
                    q = _find(old_keys, lo, hi, keys[p])
                if q >= 0:
                    ht[p, 0] = old_ht[q, 0]
                    ht[p, 1] = old_ht[q, 1]
                    ht[p, 2] = old_ht[q, 2]
                    if wide:
                        ht[p, 3] = old_ht[q, 3]
                    if rolling_hist:
                        hr[p, 0] = old_hr[q, 0]
                        hr[p, 1] = old_hr[q, 1]
                        hr[p, 2] = old_hr[q, 2]
                else:
                    ht[p, 0] = 0.0
                    ht[p, 1] = 0.0
                    ht[p, 2] = 0.0
                    if wide:
                        ht[p, 3] = 0.0
                    if rolling_hist:
                        hr[p, 0] = 0.0
                        hr[p, 1] = 0.0
                        hr[p, 2] = 0.0


@njit(**NJIT)
def transpose(m, row_start, pair_j, npairs, tcount, tstart, tlist):
    """For each sphere j, the pair slots (i, j) in increasing slot (hence increasing i) order."""
    for j in range(m):
        tcount[j] = 0
    for p in range(npairs):
        tcount[pair_j[p]] += 1
    prefix(tcount, tstart)
    for j in range(m):
        tcount[j] = tstart[j]
    for p in range(npairs):
        j = pair_j[p]
        tlist[tcount[j]] = p
        tcount[j] += 1


@njit(**NJIT)
def wall_sphere_grid(rmax, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, wsph, wsph_x,
                     wgrid, wcell_of, wcell_start, wcell_list, wcell_xyz):
    """Bin the grid's proxies into a hashed world-frame cell grid.

    A proxy e stands for (part of) the wall element ``wsph[e]``: a fixed sphere has one, its centre and
    radius; a triangle one per piece of its subdivision (Simulation._wall_index), the pieces' centroids,
    the radius ρ the piece's largest vertex distance from it, so every point of the triangle lies within ρ
    of one of its proxies; a triangle's proxies are consecutive.  ``wsph_x`` (k, 7): columns 3:6 the
    reference-frame centre, 6 the radius; columns 0:3 receive the current world centre.  ``wgrid`` (7,)
    receives lo (3), the cell size h = r_max + ρ_max + skin (a particle sphere and an element closer
    than the skin then have a proxy in neighbouring cells), the number of buckets, 0 (hashed, for
    :func:`bin_spheres`) and ρ_max, or -1 when the grid holds fixed spheres (:func:`_wall_row` then does
    not trace the clearance).  Nothing is done without proxies.
    """
    k = wsph.shape[0]
    if k == 0:
        return
    rw = 0.0
    spheres = False
    for e in range(k):
        w = wsph[e]
        b = wall_body[w]
        if wall_type[w] == SPHERE:
            spheres = True
        g0 = wsph_x[e, 3] - body_pivot0[b, 0]
        g1 = wsph_x[e, 4] - body_pivot0[b, 1]
        g2 = wsph_x[e, 5] - body_pivot0[b, 2]
        for a in range(3):
            wsph_x[e, a] = body_rot[b, a, 0] * g0 + body_rot[b, a, 1] * g1 + body_rot[b, a, 2] * g2 + body_pivot[b, a]
        rw = max(rw, wsph_x[e, 6])
    lo0 = wsph_x[0, 0]
    lo1 = wsph_x[0, 1]
    lo2 = wsph_x[0, 2]
    for e in range(1, k):
        lo0 = min(lo0, wsph_x[e, 0])
        lo1 = min(lo1, wsph_x[e, 1])
        lo2 = min(lo2, wsph_x[e, 2])
    nb = 1
    while nb * 2 <= wcell_start.shape[0] - 1:
        nb *= 2
    wgrid[0] = lo0
    wgrid[1] = lo1
    wgrid[2] = lo2
    wgrid[3] = rmax + rw + skin
    wgrid[4] = nb
    wgrid[5] = 0.0  # always hashed (bin_spheres reads nx = 0)
    wgrid[6] = -1.0 if spheres else rw
    bin_spheres(wsph_x, wgrid, wcell_of, wcell_start, wcell_list, wcell_xyz)


@njit(**NJIT, inline="always")
def _earlier_proxy_near(e, w, wsph, wcell_xyz, i0, i1, i2):
    # whether a proxy of element w before proxy e lies in the 27 cells around cell (i0, i1, i2)
    f = e - 1
    while f >= 0 and wsph[f] == w:
        if abs(wcell_xyz[f, 0] - i0) <= 1 and abs(wcell_xyz[f, 1] - i1) <= 1 and abs(wcell_xyz[f, 2] - i2) <= 1:
            return True
        f -= 1
    return False


@njit(**NJIT, inline="always")
def _wall_row(s, x, r, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, wall_k, base, lim,
              wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear):
    # The wall elements of sphere s closer than the skin: their number k, written (unsorted) to
    # wall_k[base:base + k] where base + k < lim (lim = 0: count only).  sclear[s] receives how far the
    # sphere must move against the walls to touch an element it did not list: at least the skin; for a
    # plain element |gap| - r, gap being the distance from the centre to the element's surface (the
    # plane, the rectangle, the cylinder's mantle, the triangle: contact needs it below r), where closest
    # reports it, else 0 (then the skin); the skin with fixed-sphere elements (not traced one by one).
    nwp = wplain.shape[0]
    nws = wsph.shape[0]
    k = 0
    clear = math.inf
    for e in range(nwp):
        w = wplain[e]
        y0, y1, y2 = to_reference(wall_body[w], x[s, 0], x[s, 1], x[s, 2], body_rot, body_pivot0, body_pivot)
        hit, gap, n0, n1, n2, feat = closest(wall_type[w], wall_geom[w], y0, y1, y2, r[s], skin)
        if hit:
            if base + k < lim:
                wall_k[base + k] = w
            k += 1
        else:
            clear = min(clear, abs(gap) - r[s])
    if nws > 0:
        h = wgrid[3]
        nb = int(wgrid[4])
        i0 = int(math.floor((x[s, 0] - wgrid[0]) / h))
        i1 = int(math.floor((x[s, 1] - wgrid[1]) / h))
        i2 = int(math.floor((x[s, 2] - wgrid[2]) / h))
        for c2 in range(-1, 2):
            for c1 in range(-1, 2):
                for c0 in range(-1, 2):
                    a0 = i0 + c0
                    a1 = i1 + c1
                    a2 = i2 + c2
                    cc = _bucket(a0, a1, a2, nb)
                    for q in range(wcell_start[cc], wcell_start[cc + 1]):
                        e = wcell_list[q]
                        if wcell_xyz[e, 0] != a0 or wcell_xyz[e, 1] != a1 or wcell_xyz[e, 2] != a2:
                            continue
                        w = wsph[e]
                        if _earlier_proxy_near(e, w, wsph, wcell_xyz, i0, i1, i2):
                            continue  # the element is tested through its first proxy in these cells
                        y0, y1, y2 = to_reference(wall_body[w], x[s, 0], x[s, 1], x[s, 2], body_rot, body_pivot0,
                                                  body_pivot)
                        hit, gap, n0, n1, n2, feat = closest(wall_type[w], wall_geom[w], y0, y1, y2, r[s], skin)
                        if hit:
                            if base + k < lim:
                                wall_k[base + k] = w
                            k += 1
                        else:
                            clear = min(clear, abs(gap) - r[s])
        # an element whose proxies all lie outside these 27 cells has them at least h from the sphere's centre
        # (which lies in the middle cell), so its surface at least h - ρ_max - r from the sphere's
        clear = min(clear, h - wgrid[6] - r[s])
    # 1 - 1e-9: round-off of the two distances must not make the bound exceed the truth
    sclear[s] = max(skin, clear * (1.0 - 1e-9))
    if nws > 0 and wgrid[6] < 0.0:
        sclear[s] = skin  # fixed-sphere elements: not traced one by one
    return k


@njit(**NJIT_PARALLEL)
def wall_scan(x, r, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, counts,
              row_start, wall_k, fill, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear):
    """Count or write, for each sphere, the wall elements closer than the skin (rows sorted by element).

    The elements ``wplain`` (planes, rectangles, cylinders, large triangles) are tested one by one; the
    grid's elements ``wsph`` (fixed spheres, small triangles) only from the 27 cells of the grid of
    :func:`wall_sphere_grid` around the sphere (a bed of thousands of wall spheres or a mesh of thousands
    of triangles costs a few tests per particle sphere).  Rows with grid elements are sorted
    (carry_history looks contacts up by binary search); the plain elements come in increasing order
    already.
    """
    m = x.shape[0]
    nws = wsph.shape[0]
    for s in prange(m):
        if fill:
            base = row_start[s]
            k = _wall_row(s, x, r, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, wall_k,
                          base, base + counts[s], wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear)
            if nws > 0:
                _sort_row(wall_k, base, base + k)
        else:
            counts[s] = _wall_row(s, x, r, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot,
                                  wall_k, 0, 0, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear)


@njit(**NJIT_PARALLEL)
def wall_scan_arena(x, r, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, counts, row_start,
                    scratch, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear):
    """:func:`pair_scan_arena` for the wall candidates: one pass into scratch arenas laid out by the
    current wall-contact list ``row_start``, each row's count to ``counts`` (then :func:`arenas_fit`,
    :func:`compact_arenas`, whose row sort leaves the plain elements' increasing order as it is)."""
    for blk in prange(ROW_BLOCKS):
        hi = _arena(row_start, blk + 1, ROW_BLOCKS)
        cur = _arena(row_start, blk, ROW_BLOCKS)
        for s in range(row_block(row_start, blk, ROW_BLOCKS), row_block(row_start, blk + 1, ROW_BLOCKS)):
            k = _wall_row(s, x, r, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, scratch,
                          cur, hi, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear)
            counts[s] = k
            cur += k


@njit(**NJIT)
def wall_scan_once(x, r, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, row_start, wall_k,
                   wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear):
    """Serial one-pass :func:`wall_scan` (as :func:`pair_scan_once`); returns the total."""
    m = x.shape[0]
    nws = wsph.shape[0]
    cap = wall_k.shape[0]
    total = 0
    for s in range(m):
        row_start[s] = total
        k = _wall_row(s, x, r, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, wall_k,
                      total, cap, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear)
        if nws > 0 and total + k <= cap:
            _sort_row(wall_k, total, total + k)
        total += k
    row_start[m] = total
    return total


@njit(**NJIT)
def clump_clearance(sclear, clump_start, cclear):
    """cclear[c]: the least clearance (``_wall_row``'s sclear) of clump c's spheres.  Serial (one read a sphere):
    the serial rebuild calls it too, and a serial kernel loaded from the cache that calls a parallel one
    crashes when nothing in the process has started Numba's threads (seen in the tests)."""
    for c in range(cclear.shape[0]):
        best = math.inf
        for s in range(clump_start[c], clump_start[c + 1]):
            best = min(best, sclear[s])
        cclear[c] = best


@njit(**NJIT)
def wall_reach(x, body_pivot, reach):
    """Largest distance from each wall body's pivot to any sphere centre (bounds rotational wall motion); a sphere at
    NaN is passed over.

    The square root of the largest squared distance (the same number: the root is monotone and correctly rounded),
    reduced as order keys (fmath.order_key; the loop vectoriser widens integer maxima, not floating-point ones): one
    root a body instead of one a sphere (S2 at N = 8000, two bodies: 19 µs a rebuild against 37 µs)."""
    zero = order_key(0.0)
    for b in range(body_pivot.shape[0]):
        p0 = body_pivot[b, 0]
        p1 = body_pivot[b, 1]
        p2 = body_pivot[b, 2]
        best = zero
        for s in range(x.shape[0]):
            d0 = x[s, 0] - p0
            d1 = x[s, 1] - p1
            d2 = x[s, 2] - p2
            q = d0 * d0 + d1 * d1 + d2 * d2
            k = order_key(q) if q == q else zero
            best = k if k > best else best
        reach[b] = math.sqrt(from_key(best))



# -- the near list: the listed pairs that can touch before the spheres move another margin -------------------
# The vectorised pair kernel computes every pair it is given in full, touching or not, and 43-69 % of a Verlet
# list's pairs (skin 4 mm, spheres of 10 mm) do not touch.  The stepping loop therefore hands it a sub-list of
# the listed pairs closer than a small margin, made again whenever the spheres may have moved the margin
# (stepper.run_steps).  A pair left out does not touch until then, and a pair that does not touch adds exact zeros
# to every sum: the forces are those of the whole list, bit for bit.


@njit(**NJIT, inline="always")
def _near(x, r, i, j, margin):
    # whether spheres i and j (rows of x) are closer than margin, surface to surface
    d0 = x[j, 0] - x[i, 0]
    d1 = x[j, 1] - x[i, 1]
    d2 = x[j, 2] - x[i, 2]
    rs = r[i] + r[j] + margin
    return d0 * d0 + d1 * d1 + d2 * d2 < rs * rs


@njit(**NJIT_PARALLEL)
def near_count(x, r, row_start, pair_j, margin, counts, flags):
    """``counts[i]``: the pairs of row i whose spheres are closer than ``margin`` (m), surface to surface;
    ``flags[p]`` (int32, at least the list's length) 1 for those pairs, else 0."""
    for blk in prange(ROW_BLOCKS):
        for i in range(row_block(row_start, blk, ROW_BLOCKS), row_block(row_start, blk + 1, ROW_BLOCKS)):
            n = 0
            for p in range(row_start[i], row_start[i + 1]):
                near = _near(x, r, i, pair_j[p], margin)
                flags[p] = 1 if near else 0
                n += 1 if near else 0
            counts[i] = n


@njit(**NJIT_PARALLEL)
def near_fill(row_start, pair_j, ht, flags, near_start, near_j, near_i, near_op, near_ht):
    """The near list of :func:`near_count`'s rows (``near_start``) and flags: partner, row, slot in the whole list
    and tangential history of each pair, in the whole list's order.  The history of a pair left out is zeroed in
    ``ht``: its spheres do not touch now, and the force kernel would end its contact at this step."""
    for blk in prange(ROW_BLOCKS):
        for i in range(row_block(row_start, blk, ROW_BLOCKS), row_block(row_start, blk + 1, ROW_BLOCKS)):
            q = near_start[i]
            for p in range(row_start[i], row_start[i + 1]):
                if flags[p] != 0:
                    near_j[q] = pair_j[p]
                    near_i[q] = i
                    near_op[q] = p
                    near_ht[q, 0] = ht[p, 0]
                    near_ht[q, 1] = ht[p, 1]
                    near_ht[q, 2] = ht[p, 2]
                    q += 1
                else:
                    ht[p, 0] = 0.0
                    ht[p, 1] = 0.0
                    ht[p, 2] = 0.0


@njit(**NJIT)
def near_scatter(n, near_op, near_ht, ht):
    """The near list's histories back into the whole list's slots."""
    for q in range(n):
        p = near_op[q]
        ht[p, 0] = near_ht[q, 0]
        ht[p, 1] = near_ht[q, 1]
        ht[p, 2] = near_ht[q, 2]


@njit(**NJIT)
def near_spread(n, npairs, near_op, a):
    """Rows 0 .. n - 1 of ``a``, laid out as the near list, moved in place to the whole list's slots (``near_op``,
    increasing, near_op[q] >= q), the slots of the pairs left out zeroed."""
    hi = npairs
    for q in range(n - 1, -1, -1):
        p = near_op[q]
        for s in range(p + 1, hi):
            for k in range(a.shape[1]):
                a[s, k] = 0.0
        for k in range(a.shape[1]):
            a[p, k] = a[q, k]
        hi = p
    for s in range(0, hi):
        for k in range(a.shape[1]):
            a[s, k] = 0.0

