"""Force kernels: sphere–sphere pairs (per row of the half list) and the per-sphere gather with wall contacts.

Race-free and deterministic: the pair kernel runs over rows i and writes only sphere i's
accumulators plus the pair's own slots (force on i, torque on j); the sphere kernel then runs over
spheres and adds, in fixed slot order, the opposite forces of the pairs where the sphere is j, and
its wall contacts.  The contact point of every contact is halfway through the overlap:
c = x_i + (r_i - δ/2) n for a pair (the same point seen from j), c = x - (r - δ/2) n_w at a wall.
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_thread_id, njit, prange, uint64

from gingercal.dem.kernels.contact_law import (
    CDT,
    CDT_LIGGGHTS,
    EPSD,
    anisotropy_factor,
    cdt_torque,
    effective_beta,
    hertz_mindlin,
    lever_torque,
    rolling_torque,
    with_cohesion,
)
from gingercal.dem.kernels.fmath import U1, U2, U3, U4, U5, U6, U7, U8, U9
from gingercal.dem.kernels.integrate import kick_drift_place_block, near_keys_block
from gingercal.dem.kernels.neighbours import ROW_BLOCKS, row_block
from gingercal.dem.kernels.rotation import quat_rotate_inv
from gingercal.dem.kernels.wall_geometry import (
    CYLINDER,
    PLANE,
    SPHERE,
    TRIANGLE,
    closest,
    plane_only,
    plane_or_cylinder,
    to_reference,
    to_world,
)
from gingercal.numba_config import NJIT, NJIT_PARALLEL, clone, noalias

# False in the "plain" clones of the force kernels (stepper.py; a compile-time constant to Numba): the
# optional laws (speed-dependent restitution, anisotropic friction, cohesion) and their tests are
# compiled out.  The stepping loop calls the plain clones when none of them is on.
_OPTIONAL = True
# True in the serial clone of pair_forces_spheres: its scratch is row 0 (get_thread_id needs the threading
# layer running, which a serial call does not start)
_SERIAL = False


@njit(**NJIT, inline="always")
def long_axis(cquat, c):
    """World direction of clump c's body x axis (its long principal axis), the first column of R(q)."""
    w = cquat[c, 0]
    x = cquat[c, 1]
    y = cquat[c, 2]
    z = cquat[c, 3]
    return 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)


@njit(**NJIT, inline="always")
def _row_sums(i, sf, st, esph, f0, f1, f2, t0, t1, t2, ed, ef, er):
    # sphere i's force and torque (from its row of pairs, or in total), its dissipated energies added
    sf[i, 0] = f0
    sf[i, 1] = f1
    sf[i, 2] = f2
    st[i, 0] = t0
    st[i, 1] = t1
    st[i, 2] = t2
    esph[i, 0] += ed
    esph[i, 1] += ef
    esph[i, 2] += er


@njit(**NJIT_PARALLEL)
def pair_forces(sx, sr, smat, sclump, cpos, cquat, cvel, cw, cwn, csph, cmass, cinertia, row_start, pair_j, ht, hr,
                pair_f, pair_tj, sf, st, esph, E_star, G_star, beta, mu_s, mu_r, cohesion, restitution, model, clip,
                epsd_damping, dt, rolling_hist, alpha, vref, kappa):
    """Forces of every sphere–sphere pair.

    Writes ``sf[i]``, ``st[i]`` (force, N, and torque about the sphere centre, N m, from the pairs
    of row i), ``pair_f[p]`` (force on i), ``pair_tj[p]`` (torque on j about its centre), and adds
    the dissipated energies of row i to ``esph[i, 0:3]`` (damping, friction, rolling), J.
    ``cohesion`` and ``restitution`` are (nmat, nmat) tables (Pa, 1); ``alpha`` > 0 switches on the
    speed-dependent restitution (the pair's approach speed at first overlap in ``ht[p, 3]``), with
    reference speed ``vref`` (m/s); ``kappa`` != 1 the anisotropic friction.  ``cwn`` holds each
    clump's 1/|ω| (0 at rest), ``csph`` marks the clumps of one sphere at their centre of mass (lever
    arm = the sphere's distance to the contact point; see integrate.place_spheres).
    """
    # blocks of rows with equal work (row_block: a half list's rows are not)
    for blk in prange(ROW_BLOCKS):
        for i in range(row_block(row_start, blk, ROW_BLOCKS), row_block(row_start, blk + 1, ROW_BLOCKS)):
            f0 = f1 = f2 = 0.0
            t0 = t1 = t2 = 0.0
            ed = ef = er = 0.0
            ci = sclump[i]
            for p in range(row_start[i], row_start[i + 1]):
                j = pair_j[p]
                dx = sx[j, 0] - sx[i, 0]
                dy = sx[j, 1] - sx[i, 1]
                dz = sx[j, 2] - sx[i, 2]
                d2 = dx * dx + dy * dy + dz * dz
                rsum = sr[i] + sr[j]
                if d2 >= rsum * rsum:
                    # not touching: the contact (if any) ended, its history with it
                    ht[p, 0] = ht[p, 1] = ht[p, 2] = 0.0
                    if _OPTIONAL and alpha > 0.0:
                        ht[p, 3] = 0.0
                    if rolling_hist:
                        hr[p, 0] = hr[p, 1] = hr[p, 2] = 0.0
                    pair_f[p, 0] = pair_f[p, 1] = pair_f[p, 2] = 0.0
                    pair_tj[p, 0] = pair_tj[p, 1] = pair_tj[p, 2] = 0.0
                    continue
                d = math.sqrt(d2)
                delta = rsum - d
                inv = 1.0 / d
                nx = dx * inv
                ny = dy * inv
                nz = dz * inv
                cj = sclump[j]
                ai = sr[i] - 0.5 * delta
                aj = sr[j] - 0.5 * delta
                if csph[ci] and csph[cj]:
                    # two spheres at their clumps' centres of mass: the lever arms are ai n and -aj n, so
                    # v = v_i - v_j + (ai ω_i + aj ω_j) × n (no arm vectors; the rolling arms are ai, aj)
                    a0 = a1 = a2 = b0 = b1 = b2 = 0.0
                    g0 = ai * cw[ci, 0] + aj * cw[cj, 0]
                    g1 = ai * cw[ci, 1] + aj * cw[cj, 1]
                    g2 = ai * cw[ci, 2] + aj * cw[cj, 2]
                    v0 = cvel[ci, 0] - cvel[cj, 0] + (g1 * nz - g2 * ny)
                    v1 = cvel[ci, 1] - cvel[cj, 1] + (g2 * nx - g0 * nz)
                    v2 = cvel[ci, 2] - cvel[cj, 2] + (g0 * ny - g1 * nx)
                else:
                    c0 = sx[i, 0] + ai * nx
                    c1 = sx[i, 1] + ai * ny
                    c2 = sx[i, 2] + ai * nz
                    # lever arms from the clumps' centres of mass to the contact point
                    a0 = c0 - cpos[ci, 0]
                    a1 = c1 - cpos[ci, 1]
                    a2 = c2 - cpos[ci, 2]
                    b0 = c0 - cpos[cj, 0]
                    b1 = c1 - cpos[cj, 1]
                    b2 = c2 - cpos[cj, 2]
                    v0 = (cvel[ci, 0] + cw[ci, 1] * a2 - cw[ci, 2] * a1) - (cvel[cj, 0] + cw[cj, 1] * b2
                                                                             - cw[cj, 2] * b1)
                    v1 = (cvel[ci, 1] + cw[ci, 2] * a0 - cw[ci, 0] * a2) - (cvel[cj, 1] + cw[cj, 2] * b0
                                                                             - cw[cj, 0] * b2)
                    v2 = (cvel[ci, 2] + cw[ci, 0] * a1 - cw[ci, 1] * a0) - (cvel[cj, 2] + cw[cj, 0] * b1
                                                                             - cw[cj, 1] * b0)
                Rs = sr[i] * sr[j] / rsum
                ms = cmass[ci] * cmass[cj] / (cmass[ci] + cmass[cj])
                mi = smat[i]
                mj = smat[j]
                Es = E_star[mi, mj]
                b = beta[mi, mj]
                if _OPTIONAL and alpha > 0.0:
                    if ht[p, 3] == 0.0:
                        # first step of overlap: record the normal approach speed (>= 1e-3 m/s, so never 0)
                        ht[p, 3] = max(v0 * nx + v1 * ny + v2 * nz, 1e-3)
                    b = effective_beta(restitution[mi, mj], ht[p, 3], alpha, vref)
                mu = mu_s[mi, mj]
                if _OPTIONAL and kappa != 1.0:
                    ai0, ai1, ai2 = long_axis(cquat, ci)
                    aj0, aj1, aj2 = long_axis(cquat, cj)
                    mu *= anisotropy_factor(nx, ny, nz, v0, v1, v2, dt, ht[p, 0], ht[p, 1], ht[p, 2], kappa, ai0, ai1,
                                            ai2, aj0, aj1, aj2, True)
                fx, fy, fz, fne, e_d, e_f, h0, h1, h2 = hertz_mindlin(
                    delta, nx, ny, nz, v0, v1, v2, Rs, ms, Es, G_star[mi, mj], b, mu, clip, dt,
                    ht[p, 0], ht[p, 1], ht[p, 2])
                # linear cohesion toward j (docs/contact-law.md); its energy: kernels/energy.py
                if _OPTIONAL:
                    fx, fy, fz = with_cohesion(cohesion[mi, mj], Rs, delta, nx, ny, nz, fx, fy, fz)
                ht[p, 0] = h0
                ht[p, 1] = h1
                ht[p, 2] = h2
                ri0 = ri1 = ri2 = rj0 = rj1 = rj2 = 0.0
                mur = mu_r[mi, mj]
                if mur > 0.0:
                    armi = armj = 0.0
                    if model != CDT_LIGGGHTS:  # LIGGGHTS' variant uses the reduced radius, not the arms
                        # a sphere at its clump's centre of mass: the arm is its centre's distance ai (aj)
                        armi = ai if csph[ci] else math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
                        armj = aj if csph[cj] else math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
                    if model == CDT:
                        # rolling_torque's cdt branch, with 1/|ω| once per clump (cwn)
                        ri0, ri1, ri2 = cdt_torque(mur, fne, armi, cwn[ci], cw[ci, 0], cw[ci, 1], cw[ci, 2])
                        rj0, rj1, rj2 = cdt_torque(mur, fne, armj, cwn[cj], cw[cj, 0], cw[cj, 1], cw[cj, 2])
                    else:
                        Sn = 0.0
                        Ir = 0.0
                        if model == EPSD:
                            Ii = (cinertia[ci, 0] + cinertia[ci, 1] + cinertia[ci, 2]) / 3.0 + cmass[ci] * armi * armi
                            Ij = (cinertia[cj, 0] + cinertia[cj, 1] + cinertia[cj, 2]) / 3.0 + cmass[cj] * armj * armj
                            Sn = 2.0 * Es * math.sqrt(Rs * delta)
                            Ir = Ii * Ij / (Ii + Ij)
                        k = p if rolling_hist else 0
                        ri0, ri1, ri2, rj0, rj1, rj2, g0, g1, g2 = rolling_torque(
                            model, mur, fne, nx, ny, nz, cw[ci, 0], cw[ci, 1], cw[ci, 2], cw[cj, 0], cw[cj, 1],
                            cw[cj, 2], armi, armj, Rs, Sn, Ir, epsd_damping, dt, hr[k, 0], hr[k, 1], hr[k, 2])
                        if rolling_hist:
                            hr[p, 0] = g0
                            hr[p, 1] = g1
                            hr[p, 2] = g2
                    er -= (ri0 * cw[ci, 0] + ri1 * cw[ci, 1] + ri2 * cw[ci, 2]
                           + rj0 * cw[cj, 0] + rj1 * cw[cj, 1] + rj2 * cw[cj, 2]) * dt
                ed += e_d
                ef += e_f
                f0 += fx
                f1 += fy
                f2 += fz
                # torque on i about x_i: (ai n) × F;  on j about x_j: (-aj n) × (-F) = aj n × F
                u0, u1, u2 = lever_torque(ai, nx, ny, nz, fx, fy, fz)
                t0 += u0 + ri0
                t1 += u1 + ri1
                t2 += u2 + ri2
                pair_f[p, 0] = fx
                pair_f[p, 1] = fy
                pair_f[p, 2] = fz
                u0, u1, u2 = lever_torque(aj, nx, ny, nz, fx, fy, fz)
                pair_tj[p, 0] = u0 + rj0
                pair_tj[p, 1] = u1 + rj1
                pair_tj[p, 2] = u2 + rj2
            _row_sums(i, sf, st, esph, f0, f1, f2, t0, t1, t2, ed, ef, er)


# -- the pair forces of a system of single spheres, vectorised ---------------------------------------------

#: Pairs a chunk of :func:`pair_forces_spheres` (its per-thread scratch: six columns of PAIR_CHUNK, the torque on i
#: and the energies).
PAIR_CHUNK = 256
_UCHUNK = np.uint64(PAIR_CHUNK)


@njit(**NJIT)
def uniform_spheres(sr, cmass):
    """Whether every sphere has the radius and the clump mass of the first, for a system of single spheres (one clump
    a sphere, ``cmass`` as long as ``sr``) of one size: sphere_pairs_chunk then reads them once."""
    if cmass.shape[0] != sr.shape[0]:
        return False
    for s in range(1, sr.shape[0]):
        if sr[s] != sr[0] or cmass[s] != cmass[0]:
            return False
    return True


@njit(**NJIT)
def single_material(smat):
    """The material of every sphere when they share one, else -1."""
    for s in range(1, smat.shape[0]):
        if smat[s] != smat[0]:
            return -1
    return smat[0] if smat.shape[0] else -1


@njit(**NJIT, inline="always")
def _sphere_pair(k, p0, pair_i, x, sr, v, w, wn, cmass, pair_j, h, pf, ptj, buf, Es, Gs, b, mu, mur, model, clip, dt,
                 uni, r0, m0):
    # pair p0 + k of sphere_pairs_chunk, with its material pair's E*, G*, β, μ_s and μ_r; ``uni`` (a constant where
    # it is inlined): every sphere has the radius r0 and the mass m0, which are then not gathered pair by pair (the
    # same values, so the same bits; R* and m*, of loop constants, are computed once)
    p = p0 + k
    p3 = p + p + p
    i = pair_i[p]
    j = pair_j[p]
    i3 = uint64(i + i + i)
    j3 = uint64(j + j + j)
    if uni:
        r_i = r_j = r0
        m_i = m_j = m0
    else:
        r_i = sr[i]
        r_j = sr[j]
        m_i = cmass[i]
        m_j = cmass[j]
    dx = x[j3] - x[i3]
    dy = x[j3 + U1] - x[i3 + U1]
    dz = x[j3 + U2] - x[i3 + U2]
    d2 = dx * dx + dy * dy + dz * dz
    rsum = r_i + r_j
    touch = d2 < rsum * rsum
    d = math.sqrt(d2)
    delta = rsum - d
    inv = 1.0 / d
    nx = dx * inv
    ny = dy * inv
    nz = dz * inv
    ai = r_i - 0.5 * delta
    aj = r_j - 0.5 * delta
    # both spheres at their clumps' centres: v = v_i - v_j + (ai ω_i + aj ω_j) × n
    g0 = ai * w[i3] + aj * w[j3]
    g1 = ai * w[i3 + U1] + aj * w[j3 + U1]
    g2 = ai * w[i3 + U2] + aj * w[j3 + U2]
    v0 = v[i3] - v[j3] + (g1 * nz - g2 * ny)
    v1 = v[i3 + U1] - v[j3 + U1] + (g2 * nx - g0 * nz)
    v2 = v[i3 + U2] - v[j3 + U2] + (g0 * ny - g1 * nx)
    Rs = r_i * r_j / rsum
    ms = m_i * m_j / (m_i + m_j)
    fx, fy, fz, fne, e_d, e_f, h0, h1, h2 = hertz_mindlin(
        delta, nx, ny, nz, v0, v1, v2, Rs, ms, Es, Gs, b, mu, clip, dt,
        h[p3], h[p3 + U1], h[p3 + U2])
    if model == CDT:
        ri0, ri1, ri2 = cdt_torque(mur, fne, ai, wn[i], w[i3], w[i3 + U1], w[i3 + U2])
        rj0, rj1, rj2 = cdt_torque(mur, fne, aj, wn[j], w[j3], w[j3 + U1], w[j3 + U2])
    else:
        ri0, ri1, ri2, rj0, rj1, rj2, _m0, _m1, _m2 = rolling_torque(
            CDT_LIGGGHTS, mur, fne, nx, ny, nz, w[i3], w[i3 + U1], w[i3 + U2], w[j3], w[j3 + U1], w[j3 + U2],
            0.0, 0.0, Rs, 0.0, 0.0, 0.0, dt, 0.0, 0.0, 0.0)
    e_r = 0.0
    if mur > 0.0:
        e_r = (ri0 * w[i3] + ri1 * w[i3 + U1] + ri2 * w[i3 + U2]
               + rj0 * w[j3] + rj1 * w[j3 + U1] + rj2 * w[j3 + U2]) * dt
    u0, u1, u2 = lever_torque(ai, nx, ny, nz, fx, fy, fz)
    t0 = u0 + ri0
    t1 = u1 + ri1
    t2 = u2 + ri2
    u0, u1, u2 = lever_torque(aj, nx, ny, nz, fx, fy, fz)
    u0 += rj0
    u1 += rj1
    u2 += rj2
    if not touch:
        # not touching: the contact (if any) ended, its history with it
        h0 = h1 = h2 = fx = fy = fz = t0 = t1 = t2 = u0 = u1 = u2 = e_d = e_f = e_r = 0.0
    h[p3] = h0
    h[p3 + U1] = h1
    h[p3 + U2] = h2
    pf[p3] = fx
    pf[p3 + U1] = fy
    pf[p3 + U2] = fz
    ptj[p3] = u0
    ptj[p3 + U1] = u1
    ptj[p3 + U2] = u2
    buf[k] = t0
    buf[_UCHUNK + k] = t1
    buf[_UCHUNK + _UCHUNK + k] = t2
    buf[U3 * _UCHUNK + k] = e_d
    buf[U4 * _UCHUNK + k] = e_f
    buf[U5 * _UCHUNK + k] = e_r


@noalias
@njit(**NJIT)
def sphere_pairs_chunk(p0, n, pair_i, x, sr, smat, v, w, wn, cmass, pair_j, h, pf, ptj, buf, E_star, G_star, beta,
                       mu_s, mu_r, mat1, uni, model, clip, dt):
    """pair_forces' loop body for the pairs p0 .. p0 + n - 1 (uint64) of spheres that are their own clumps.

    Sphere i is clump i; ``pair_i[p]`` is the row of pair p (neighbours.row_owners); ``x``, ``v``, ``w``, ``h``,
    ``pf``, ``ptj`` are flat views (x[3 i + k]).  Written for the loop vectoriser (numba_config, "vectorised kernels"; a
    kernel of its own, compiled with its arrays noalias: inlined into a parallel region's loop, LLVM could
    no longer tell the views apart): every pair is computed, and a pair that does not touch stores zeros
    (selects, not branches).  The same operations in the same order as :func:`pair_forces`: bit-identical
    forces.  Writes the pair's slots (h, pf, ptj) and, in ``buf``, column c of pair k at c PAIR_CHUNK + k:
    the torque on i (0-2) and the energies dissipated by damping, friction and rolling (3-5), for the row
    sums.  ``mat1`` >= 0: every sphere is of that material (the tables' values are read once, not gathered
    pair by pair); -1: they differ.  ``uni`` (with ``mat1`` >= 0): every sphere has the same radius and mass
    (:func:`uniform_spheres`), read once.
    """
    if mat1 >= 0:
        Es = E_star[mat1, mat1]
        Gs = G_star[mat1, mat1]
        b = beta[mat1, mat1]
        mu = mu_s[mat1, mat1]
        mur = mu_r[mat1, mat1]
        if uni and n > 0:
            r0 = sr[0]
            m0 = cmass[0]
            for k in range(n):
                _sphere_pair(k, p0, pair_i, x, sr, v, w, wn, cmass, pair_j, h, pf, ptj, buf, Es, Gs, b, mu, mur, model,
                             clip, dt, True, r0, m0)
        else:
            for k in range(n):
                _sphere_pair(k, p0, pair_i, x, sr, v, w, wn, cmass, pair_j, h, pf, ptj, buf, Es, Gs, b, mu, mur, model,
                             clip, dt, False, 0.0, 0.0)
    else:
        for k in range(n):
            mi = smat[pair_i[p0 + k]]
            mj = smat[pair_j[p0 + k]]
            _sphere_pair(k, p0, pair_i, x, sr, v, w, wn, cmass, pair_j, h, pf, ptj, buf, E_star[mi, mj], G_star[mi, mj],
                         beta[mi, mj], mu_s[mi, mj], mu_r[mi, mj], model, clip, dt, False, 0.0, 0.0)


@njit(**NJIT_PARALLEL)
def pair_forces_spheres(x, sr, smat, v, w, cwn, cmass, row_start, pair_j, pair_i, h, pf, ptj, sf, st, esph, E_star,
                        G_star, beta, mu_s, mu_r, mat1, uni, model, clip, dt, pbuf):
    """:func:`pair_forces` (the plain laws, ``cdt`` or ``cdt_liggghts`` rolling) for a system whose clumps are all
    single spheres at their centres of mass (integrate.all_plain_spheres), bit-identical to it.

    Each block of rows goes in chunks of PAIR_CHUNK pairs through :func:`sphere_pairs_chunk`, written for
    LLVM's loop vectoriser, then its rows are summed in the order of pair_forces. ``pair_i`` holds the row of every pair
    (neighbours.row_owners). ``pbuf`` (threads, at least 6 PAIR_CHUNK; WALL_COLUMNS PAIR_CHUNK, shared with
    sphere_forces_kick_spheres) float64 is the scratch of each thread (numba.get_thread_id). ``x``, ``v``, ``w``,
    ``h``, ``pf``, ``ptj`` are flat views (``reshape(-1)``, made by the caller: made here, LLVM loses track of which
    argument each view is and gives up the vectorisation) of ``sx``, ``cvel``, ``cw``, ``ht`` (three columns of ξ),
    ``pair_f`` and ``pair_tj``. ``mat1``: the one material of every sphere, or -1 (:func:`single_material`); ``uni``:
    every sphere of one radius and mass (:func:`uniform_spheres`).
    """
    for blk in prange(ROW_BLOCKS):
        tid = 0 if _SERIAL else get_thread_id()
        buf = pbuf[tid]
        r0 = row_block(row_start, blk, ROW_BLOCKS)
        r1 = row_block(row_start, blk + 1, ROW_BLOCKS)
        # running sums of the current row i (carried from chunk to chunk); rows without pairs get zeros
        i = r0
        f0 = f1 = f2 = t0 = t1 = t2 = ed = ef = er = 0.0
        p = row_start[r0]
        end = row_start[r1]
        while p < end:
            n = min(PAIR_CHUNK, end - p)
            sphere_pairs_chunk(uint64(p), uint64(n), pair_i, x, sr, smat, v, w, cwn, cmass, pair_j, h, pf, ptj, buf,
                               E_star, G_star, beta, mu_s, mu_r, mat1, uni, model, clip, dt)
            for k in range(n):
                r = pair_i[p + k]
                while i < r:
                    _row_sums(i, sf, st, esph, f0, f1, f2, t0, t1, t2, ed, ef, er)
                    f0 = f1 = f2 = t0 = t1 = t2 = ed = ef = er = 0.0
                    i += 1
                q = 3 * (p + k)
                f0 += pf[q]
                f1 += pf[q + 1]
                f2 += pf[q + 2]
                t0 += buf[k]
                t1 += buf[PAIR_CHUNK + k]
                t2 += buf[2 * PAIR_CHUNK + k]
                ed += buf[3 * PAIR_CHUNK + k]
                ef += buf[4 * PAIR_CHUNK + k]
                er -= buf[5 * PAIR_CHUNK + k]
            p += n
        while i < r1:
            _row_sums(i, sf, st, esph, f0, f1, f2, t0, t1, t2, ed, ef, er)
            f0 = f1 = f2 = t0 = t1 = t2 = ed = ef = er = 0.0
            i += 1


@njit(**NJIT, inline="always")
def _store_kick_spin(c, F0, F1, F2, T0, T1, T2, hdt, cmass, cquat, cforce, ctorque, cL):
    # clump c's force and torque stored, its body-frame angular momentum kicked over hdt; returns hdt / m for
    # the velocity's kick (which the callers write through their own view of the velocities)
    cforce[c, 0] = F0
    cforce[c, 1] = F1
    cforce[c, 2] = F2
    ctorque[c, 0] = T0
    ctorque[c, 1] = T1
    ctorque[c, 2] = T2
    tb0, tb1, tb2 = quat_rotate_inv(cquat[c, 0], cquat[c, 1], cquat[c, 2], cquat[c, 3], T0, T1, T2)
    cL[c, 0] += hdt * tb0
    cL[c, 1] += hdt * tb1
    cL[c, 2] += hdt * tb2
    return hdt / cmass[c]


@njit(**NJIT, inline="always")
def _j_sums(s, sf, st, tstart, tlist, pair_f, pair_tj):
    # sphere s's force and torque from its own row (sf, st) less the pairs where it is j, in slot order
    f0 = sf[s, 0]
    f1 = sf[s, 1]
    f2 = sf[s, 2]
    t0 = st[s, 0]
    t1 = st[s, 1]
    t2 = st[s, 2]
    for q in range(tstart[s], tstart[s + 1]):
        p = tlist[q]
        f0 -= pair_f[p, 0]
        f1 -= pair_f[p, 1]
        f2 -= pair_f[p, 2]
        t0 += pair_tj[p, 0]
        t1 += pair_tj[p, 1]
        t2 += pair_tj[p, 2]
    return f0, f1, f2, t0, t1, t2


@njit(**NJIT, inline="always")
def _wall_point_velocity(b, c0, c1, c2, body_pivot, body_vel, body_omega):
    # wall body b's angular velocity and the velocity of its point c (translation plus rotation about the pivot)
    e0 = c0 - body_pivot[b, 0]
    e1 = c1 - body_pivot[b, 1]
    e2 = c2 - body_pivot[b, 2]
    ww0 = body_omega[b, 0]
    ww1 = body_omega[b, 1]
    ww2 = body_omega[b, 2]
    return (ww0, ww1, ww2, body_vel[b, 0] + ww1 * e2 - ww2 * e1, body_vel[b, 1] + ww2 * e0 - ww0 * e2,
            body_vel[b, 2] + ww0 * e1 - ww1 * e0)


@njit(**NJIT, inline="always")
def wall_contact_geometry(w, x0, x1, x2, r, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot):
    """(hit, gap, n_world (3), feature) of sphere (x, r) and wall element w in its current pose."""
    b = wall_body[w]
    y0, y1, y2 = to_reference(b, x0, x1, x2, body_rot, body_pivot0, body_pivot)
    hit, gap, m0, m1, m2, feat = closest(wall_type[w], wall_geom[w], y0, y1, y2, r, 0.0)
    n0, n1, n2 = to_world(b, m0, m1, m2, body_rot)
    return hit and gap < r, gap, n0, n1, n2, feat


@njit(**NJIT, inline="always")
def _mesh_duplicate(q, s, sx, sr, wall_start, wall_k, wall_type, wall_body, wall_geom, body_rot, body_pivot0,
                    body_pivot, gap, n0, n1, n2):
    # An edge or vertex contact of a triangle is dropped when the sphere has a face contact with the
    # same mesh (its neighbour face carries the contact) or when an earlier triangle of the mesh
    # already gave the same closest point (a shared edge or vertex): one contact per feature.
    w = wall_k[q]
    b = wall_body[w]
    r = sr[s]
    for q2 in range(wall_start[s], wall_start[s + 1]):
        if q2 == q:
            continue
        w2 = wall_k[q2]
        if wall_type[w2] != TRIANGLE or wall_body[w2] != b:
            continue
        hit, g2, m0, m1, m2, f2 = wall_contact_geometry(w2, sx[s, 0], sx[s, 1], sx[s, 2], r, wall_type, wall_body,
                                                        wall_geom, body_rot, body_pivot0, body_pivot)
        if not hit:
            continue
        if f2 == 0:
            return True
        if q2 < q and abs(g2 - gap) <= 1e-9 * r and (m0 * n0 + m1 * n1 + m2 * n2) > 1.0 - 1e-9:
            return True
    return False


@njit(**NJIT, inline="always")
def _no_history(h, q):
    # every column of a contact's history is zero (a contact that has not started)
    for k in range(h.shape[1]):
        if h[q, k] != 0.0:
            return False
    return True


@njit(**NJIT_PARALLEL)
def sphere_forces_kick(sx, sr, smat, sclump, cpos, cquat, cvel, cw, cwn, csph, cmass, cinertia, tstart, tlist, pair_f,
                       pair_tj, wall_start, wall_k, wht, whr, wact, wall_type, wall_body, wall_mat, wall_geom, body_rot,
                       body_pivot0, body_pivot, body_vel, body_omega, sf, st, esph, E_star, G_star, beta, mu_s, mu_r,
                       cohesion, restitution, model, clip, epsd_damping, dt, rolling_hist, alpha, vref, kappa,
                       clump_start, cL, cforce, ctorque, gx, gy, gz):
    """Complete each sphere's force and torque, sum them onto its clump with gravity, half kick.

    Per sphere: the pairs where it is j, then its wall contacts; ``sf``, ``st`` receive the
    sphere's total force (N) and torque about its centre (N m).  ``wact`` (cap,) int8 is scratch:
    for mesh slots 1 when a live contact this step, 0 when not (out of reach or a duplicate
    feature); 2 for the other walls (decided by their geometry).  Adds to ``esph[s]`` the energies
    of its wall contacts: damping, friction, rolling (J) and in column 3 the work done on it by
    moving walls.  Per clump (one pass over the clumps, sphere by sphere in index order, as a
    separate gather would): ``cforce`` (N, with gravity ``(gx, gy, gz)`` m/s²) and the world torque
    ``ctorque`` (N m) about the centre of mass, then the half kick of ``cvel`` and the body-frame
    angular momentum ``cL`` over dt/2.
    """
    n = cpos.shape[0]
    hdt = 0.5 * dt
    for cc in prange(n):
        F0 = cmass[cc] * gx
        F1 = cmass[cc] * gy
        F2 = cmass[cc] * gz
        T0 = T1 = T2 = 0.0
        for s in range(clump_start[cc], clump_start[cc + 1]):
            f0, f1, f2, t0, t1, t2 = _j_sums(s, sf, st, tstart, tlist, pair_f, pair_tj)
            ed = ef = er = ew = 0.0
            c = sclump[s]
            r = sr[s]
            ws = wall_start[s]
            we = wall_start[s + 1]
            # pass 1: which mesh slots are live contacts (one contact per mesh feature); 2 = decide in pass 3
            for q in range(ws, we):
                w = wall_k[q]
                if wall_type[w] != TRIANGLE:
                    wact[q] = 2
                    continue
                hit, gap, n0, n1, n2, feat = wall_contact_geometry(w, sx[s, 0], sx[s, 1], sx[s, 2], r, wall_type,
                                                                   wall_body, wall_geom, body_rot, body_pivot0, body_pivot)
                if hit and wall_type[w] == TRIANGLE and feat != 0:
                    if _mesh_duplicate(q, s, sx, sr, wall_start, wall_k, wall_type, wall_body, wall_geom, body_rot,
                                       body_pivot0, body_pivot, gap, n0, n1, n2):
                        hit = False
                wact[q] = 1 if hit else 0
            # pass 2: a contact sliding onto a neighbouring triangle of the same mesh keeps its history
            for q in range(ws, we):
                w = wall_k[q]
                if wact[q] != 1 or wall_type[w] != TRIANGLE or not _no_history(wht, q):
                    continue
                for q2 in range(ws, we):
                    w2 = wall_k[q2]
                    if q2 == q or wact[q2] != 0 or wall_type[w2] != TRIANGLE or wall_body[w2] != wall_body[w]:
                        continue
                    if not _no_history(wht, q2):
                        for k in range(wht.shape[1]):
                            wht[q, k] = wht[q2, k]
                            wht[q2, k] = 0.0
                        if rolling_hist:
                            for k in range(3):
                                whr[q, k] = whr[q2, k]
                                whr[q2, k] = 0.0
                        break
            # pass 3: forces of the live contacts
            for q in range(ws, we):
                w = wall_k[q]
                hit, gap, n0, n1, n2, feat = wall_contact_geometry(w, sx[s, 0], sx[s, 1], sx[s, 2], r, wall_type,
                                                                   wall_body, wall_geom, body_rot, body_pivot0, body_pivot)
                if wact[q] == 0 or not hit:
                    wht[q, 0] = wht[q, 1] = wht[q, 2] = 0.0
                    if _OPTIONAL and alpha > 0.0:
                        wht[q, 3] = 0.0
                    if rolling_hist:
                        whr[q, 0] = whr[q, 1] = whr[q, 2] = 0.0
                    continue
                delta = r - gap
                b = wall_body[w]
                # law normal from the sphere (body i) toward the wall (body j)
                nx = -n0
                ny = -n1
                nz = -n2
                ai = r - 0.5 * delta
                c0 = sx[s, 0] + ai * nx
                c1 = sx[s, 1] + ai * ny
                c2 = sx[s, 2] + ai * nz
                a0 = c0 - cpos[c, 0]
                a1 = c1 - cpos[c, 1]
                a2 = c2 - cpos[c, 2]
                ww0, ww1, ww2, vw0, vw1, vw2 = _wall_point_velocity(b, c0, c1, c2, body_pivot, body_vel, body_omega)
                v0 = cvel[c, 0] + cw[c, 1] * a2 - cw[c, 2] * a1 - vw0
                v1 = cvel[c, 1] + cw[c, 2] * a0 - cw[c, 0] * a2 - vw1
                v2 = cvel[c, 2] + cw[c, 0] * a1 - cw[c, 1] * a0 - vw2
                mi = smat[s]
                mj = wall_mat[w]
                Es = E_star[mi, mj]
                # R* = r at a surface; two spheres' reduced radius at a fixed wall sphere (also the rolling radius)
                Rs = r
                if wall_type[w] == SPHERE:
                    Rs = r * wall_geom[w, 3] / (r + wall_geom[w, 3])
                bw = beta[mi, mj]
                if _OPTIONAL and alpha > 0.0:
                    if wht[q, 3] == 0.0:
                        wht[q, 3] = max(v0 * nx + v1 * ny + v2 * nz, 1e-3)
                    bw = effective_beta(restitution[mi, mj], wht[q, 3], alpha, vref)
                mu = mu_s[mi, mj]
                if _OPTIONAL and kappa != 1.0:
                    ax, ay, az = long_axis(cquat, c)
                    mu *= anisotropy_factor(nx, ny, nz, v0, v1, v2, dt, wht[q, 0], wht[q, 1], wht[q, 2], kappa, ax, ay,
                                            az, 0.0, 0.0, 0.0, False)
                fx, fy, fz, fne, e_d, e_f, h0, h1, h2 = hertz_mindlin(
                    delta, nx, ny, nz, v0, v1, v2, Rs, cmass[c], Es, G_star[mi, mj], bw, mu, clip, dt,
                    wht[q, 0], wht[q, 1], wht[q, 2])
                if _OPTIONAL:
                    fx, fy, fz = with_cohesion(cohesion[mi, mj], Rs, delta, nx, ny, nz, fx, fy, fz)
                wht[q, 0] = h0
                wht[q, 1] = h1
                wht[q, 2] = h2
                armi = Ii = Sn = 0.0
                if model != CDT_LIGGGHTS:
                    armi = ai if csph[c] else math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
                if model == CDT:
                    # as in pair_forces: the wall gets no torque; 1/|ω| from cwn
                    ri0, ri1, ri2 = cdt_torque(mu_r[mi, mj], fne, armi, cwn[c], cw[c, 0], cw[c, 1], cw[c, 2])
                else:
                    if model == EPSD:
                        Ii = (cinertia[c, 0] + cinertia[c, 1] + cinertia[c, 2]) / 3.0 + cmass[c] * armi * armi
                        Sn = 2.0 * Es * math.sqrt(Rs * delta)
                    k = q if rolling_hist else 0
                    ri0, ri1, ri2, rj0, rj1, rj2, g0, g1, g2 = rolling_torque(
                        model, mu_r[mi, mj], fne, nx, ny, nz, cw[c, 0], cw[c, 1], cw[c, 2], ww0, ww1, ww2, armi, -1.0,
                        Rs, Sn, Ii, epsd_damping, dt, whr[k, 0], whr[k, 1], whr[k, 2])
                    if rolling_hist:
                        whr[q, 0] = g0
                        whr[q, 1] = g1
                        whr[q, 2] = g2
                wall_rot_work = 0.0
                if model != CDT:
                    wall_rot_work = ri0 * ww0 + ri1 * ww1 + ri2 * ww2
                er -= (ri0 * cw[c, 0] + ri1 * cw[c, 1] + ri2 * cw[c, 2] - wall_rot_work) * dt
                ew += (fx * vw0 + fy * vw1 + fz * vw2 + wall_rot_work) * dt
                ed += e_d
                ef += e_f
                f0 += fx
                f1 += fy
                f2 += fz
                u0, u1, u2 = lever_torque(ai, nx, ny, nz, fx, fy, fz)
                t0 += u0 + ri0
                t1 += u1 + ri1
                t2 += u2 + ri2
            _row_sums(s, sf, st, esph, f0, f1, f2, t0, t1, t2, ed, ef, er)
            esph[s, 3] += ew

            # gather onto the clump (what gather_kick did, in the same order)
            ga0 = sx[s, 0] - cpos[cc, 0]
            ga1 = sx[s, 1] - cpos[cc, 1]
            ga2 = sx[s, 2] - cpos[cc, 2]
            F0 += f0
            F1 += f1
            F2 += f2
            T0 += ga1 * f2 - ga2 * f1 + t0
            T1 += ga2 * f0 - ga0 * f2 + t1
            T2 += ga0 * f1 - ga1 * f0 + t2
        im = _store_kick_spin(cc, F0, F1, F2, T0, T1, T2, hdt, cmass, cquat, cforce, ctorque, cL)
        cvel[cc, 0] += im * F0
        cvel[cc, 1] += im * F1
        cvel[cc, 2] += im * F2


# -- the wall contacts, gather and half kick of a system of single spheres, vectorised -----------------------

#: Columns of a wall-contact slot's results in a chunk of :func:`sphere_forces_kick_spheres` (PAIR_CHUNK slots a
#: chunk, in the same per-thread scratch as the pairs'): force (0-2), torque about the sphere's centre (3-5),
#: energy dissipated by damping (6) and friction (7), the rolling term (8) and the moving wall's work (9).
WALL_COLUMNS = 10
#: Blocks of spheres of sphere_forces_kick_spheres: fewer than the pair kernels' ROW_BLOCKS, so that a block's
#: wall contacts fill the vectorised chunks
WALL_BLOCKS = 8


@njit(**NJIT, inline="always")
def _sphere_wall(s, x, sr, smat, cpos, v, w, wn, cmass, wl, xi0, xi1, xi2, wall_type, wall_body, wall_mat, wall_geom,
                 body_rot, body_pivot0, body_pivot, body_vel, body_omega, E_star, G_star, beta, mu_s, mu_r, model, clip,
                 dt):
    # pass 3 of sphere_forces_kick for a contact of sphere s (its own clump) with wall element wl, history ξ:
    # (hit, force (3), torque about the centre (3), e_d, e_f, the rolling term, the wall's work, ξ updated (3));
    # at most 30 arguments, or CPython passes them as *args, which Numba's inliner refuses
    s3 = uint64(s + s + s)
    r = sr[s]
    b = wall_body[wl]
    y0, y1, y2 = to_reference(b, x[s3], x[s3 + U1], x[s3 + U2], body_rot, body_pivot0, body_pivot)
    hit, gap, m0, m1, m2 = plane_or_cylinder(wall_type[wl], wall_geom, wl, y0, y1, y2, r)
    n0, n1, n2 = to_world(b, m0, m1, m2, body_rot)
    hit = hit and gap < r
    delta = r - gap
    nx = -n0
    ny = -n1
    nz = -n2
    ai = r - 0.5 * delta
    c0 = x[s3] + ai * nx
    c1 = x[s3 + U1] + ai * ny
    c2 = x[s3 + U2] + ai * nz
    a0 = c0 - cpos[s3]
    a1 = c1 - cpos[s3 + U1]
    a2 = c2 - cpos[s3 + U2]
    ww0, ww1, ww2, vw0, vw1, vw2 = _wall_point_velocity(b, c0, c1, c2, body_pivot, body_vel, body_omega)
    w0 = w[s3]
    w1 = w[s3 + U1]
    w2 = w[s3 + U2]
    v0 = v[s3] + w1 * a2 - w2 * a1 - vw0
    v1 = v[s3 + U1] + w2 * a0 - w0 * a2 - vw1
    v2 = v[s3 + U2] + w0 * a1 - w1 * a0 - vw2
    mi = smat[s]
    mj = wall_mat[wl]
    Es = E_star[mi, mj]
    Rs = r  # R* = r at a plane or a cylinder, and the rolling radius
    mur = mu_r[mi, mj]
    fx, fy, fz, fne, e_d, e_f, h0, h1, h2 = hertz_mindlin(
        delta, nx, ny, nz, v0, v1, v2, Rs, cmass[s], Es, G_star[mi, mj], beta[mi, mj], mu_s[mi, mj], clip, dt,
        xi0, xi1, xi2)
    if model == CDT:
        ri0, ri1, ri2 = cdt_torque(mur, fne, ai, wn[s], w0, w1, w2)
        wall_rot_work = 0.0
    else:
        ri0, ri1, ri2, _r0, _r1, _r2, _m0, _m1, _m2 = rolling_torque(
            CDT_LIGGGHTS, mur, fne, nx, ny, nz, w0, w1, w2, ww0, ww1, ww2, 0.0, -1.0, Rs, 0.0, 0.0, 0.0, dt, 0.0,
            0.0, 0.0)
        wall_rot_work = ri0 * ww0 + ri1 * ww1 + ri2 * ww2
    u0, u1, u2 = lever_torque(ai, nx, ny, nz, fx, fy, fz)
    e_r = (ri0 * w0 + ri1 * w1 + ri2 * w2 - wall_rot_work) * dt
    e_w = (fx * vw0 + fy * vw1 + fz * vw2 + wall_rot_work) * dt
    return hit, fx, fy, fz, u0 + ri0, u1 + ri1, u2 + ri2, e_d, e_f, e_r, e_w, h0, h1, h2


@noalias
@njit(**NJIT)
def sphere_walls_chunk(q0, n, rows, x, sr, smat, cpos, v, w, wn, cmass, wall_k, h, wact, wall_type, wall_body,
                       wall_mat, wall_geom, body_rot, body_pivot0, body_pivot, body_vel, body_omega, buf, E_star,
                       G_star, beta, mu_s, mu_r, model, clip, dt):
    """The wall contacts of sphere_forces_kick for the slots q0 .. q0 + n - 1 (uint64) of spheres that are their own
    clumps, every wall element an infinite plane or a cylinder; ``rows[k]`` is the sphere of slot q0 + k.

    Written for the loop vectoriser as :func:`sphere_pairs_chunk` is: every slot is computed, selects instead of
    branches; the same operations in the same order as :func:`sphere_forces_kick`.  Writes the slot's history
    (``h``, the flat view of three columns of ξ), ``wact[q]`` (1 a contact this step, 0 not) and, in ``buf``, column
    c of slot k at c PAIR_CHUNK + k (WALL_COLUMNS columns).
    """
    for k in range(n):
        q = q0 + k
        q3 = q + q + q
        hit, fx, fy, fz, t0, t1, t2, e_d, e_f, e_r, e_w, h0, h1, h2 = _sphere_wall(
            rows[k], x, sr, smat, cpos, v, w, wn, cmass, wall_k[q], h[q3], h[q3 + U1], h[q3 + U2], wall_type,
            wall_body, wall_mat, wall_geom, body_rot, body_pivot0, body_pivot, body_vel, body_omega, E_star, G_star,
            beta, mu_s, mu_r, model, clip, dt)
        if not hit:
            # out of reach: the contact (if any) ended, its history with it
            h0 = h1 = h2 = 0.0
        h[q3] = h0
        h[q3 + U1] = h1
        h[q3 + U2] = h2
        wact[q] = 1 if hit else 0
        buf[k] = fx
        buf[_UCHUNK + k] = fy
        buf[U2 * _UCHUNK + k] = fz
        buf[U3 * _UCHUNK + k] = t0
        buf[U4 * _UCHUNK + k] = t1
        buf[U5 * _UCHUNK + k] = t2
        buf[U6 * _UCHUNK + k] = e_d
        buf[U7 * _UCHUNK + k] = e_f
        buf[U8 * _UCHUNK + k] = e_r
        buf[U9 * _UCHUNK + k] = e_w


# sphere_walls_chunk for chunks whose slots are all on planes (wall_geometry.plane_only): a floor under a pile, the
# walls of a box; the same operations, without the cylinder's
_sphere_wall_planes = clone(_sphere_wall, "_planes", {"plane_or_cylinder": plane_only}, dict(NJIT, inline="always"))
sphere_walls_chunk_planes = noalias(clone(sphere_walls_chunk, "_planes", {"_sphere_wall": _sphere_wall_planes}))


@njit(**NJIT)
def _all_planes(q0, n, wall_k, wall_type):
    # whether the slots q0 .. q0 + n - 1 are all on planes
    for q in range(q0, q0 + n):
        if wall_type[wall_k[q]] != PLANE:
            return False
    return True


@noalias
@njit(**NJIT)
def kick_spheres(s0, s1, x, cpos, cquat, v, cmass, cL, cforce, ctorque, hdt, gx, gy, gz):
    """The gather and half kick of sphere_forces_kick_spheres for the spheres s0 .. s1 - 1 (uint64), each its own
    clump, bit-identical to sphere_forces_kick's (the same operations in the same order).

    ``cforce``, ``ctorque`` hold each sphere's sums of its contacts' forces and torques (about its centre) on entry,
    and its total force (gravity added) and torque about its clump's centre of mass on return; ``cL`` (body frame)
    and ``v`` are kicked over ``hdt``.  Every array but ``cmass`` is a flat view (x[3 s + k], cquat[4 s + k]), so
    that LLVM vectorises the loop (numba_config, "vectorised kernels").  Scalar, in the sphere loop of
    sphere_forces_kick_spheres, the same work made that kernel 1.10-1.12x slower on a settled S2 pile of 2000
    spheres (docs/engine.md, session 24).  Flat views and uint64 indices are what keep it apart from
    _store_kick_spin, which the general kernels call.
    """
    for s in range(s0, s1):
        s3 = s + s + s
        s4 = s3 + s
        f0 = cforce[s3]
        f1 = cforce[s3 + U1]
        f2 = cforce[s3 + U2]
        t0 = ctorque[s3]
        t1 = ctorque[s3 + U1]
        t2 = ctorque[s3 + U2]
        ga0 = x[s3] - cpos[s3]
        ga1 = x[s3 + U1] - cpos[s3 + U1]
        ga2 = x[s3 + U2] - cpos[s3 + U2]
        F0 = cmass[s] * gx + f0
        F1 = cmass[s] * gy + f1
        F2 = cmass[s] * gz + f2
        T0 = 0.0 + (ga1 * f2 - ga2 * f1 + t0)
        T1 = 0.0 + (ga2 * f0 - ga0 * f2 + t1)
        T2 = 0.0 + (ga0 * f1 - ga1 * f0 + t2)
        cforce[s3] = F0
        cforce[s3 + U1] = F1
        cforce[s3 + U2] = F2
        ctorque[s3] = T0
        ctorque[s3 + U1] = T1
        ctorque[s3 + U2] = T2
        # as _store_kick_spin
        tb0, tb1, tb2 = quat_rotate_inv(cquat[s4], cquat[s4 + U1], cquat[s4 + U2], cquat[s4 + U3], T0, T1, T2)
        cL[s3] += hdt * tb0
        cL[s3 + U1] += hdt * tb1
        cL[s3 + U2] += hdt * tb2
        im = hdt / cmass[s]
        v[s3] += im * F0
        v[s3 + U1] += im * F1
        v[s3 + U2] += im * F2


@njit(**NJIT)
def planes_and_cylinders(wall_type):
    """Whether every wall element is an infinite plane or a cylinder (the walls of sphere_walls_chunk)."""
    for w in range(wall_type.shape[0]):
        if wall_type[w] != PLANE and wall_type[w] != CYLINDER:
            return False
    return True


@njit(**NJIT_PARALLEL)
def sphere_forces_kick_spheres(x, sr, smat, cpos, cquat, v, w, cwn, cmass, tstart, tlist, pair_f, pair_tj, wall_start,
                               wall_k, h, wact, wall_type, wall_body, wall_mat, wall_geom, body_rot, body_pivot0,
                               body_pivot, body_vel, body_omega, sf, st, esph, E_star, G_star, beta, mu_s, mu_r, model,
                               clip, dt, cL, cforce, ctorque, gx, gy, gz, pbuf, ibuf, drift, inertia, sx_build, cdisp,
                               box, cclear, near_disp, wdisp, keys):
    """:func:`sphere_forces_kick` (the plain laws, ``cdt`` or ``cdt_liggghts`` rolling, walls of infinite planes and
    cylinders only: :func:`planes_and_cylinders`) for a system whose clumps are all single spheres at their centres of
    mass, bit-identical to it.

    Each block of spheres goes through its wall-contact slots in chunks of PAIR_CHUNK (:func:`sphere_walls_chunk`,
    vectorised) ahead of the spheres that own them; each sphere then adds, in the general kernel's order, the
    pairs where it is j and its wall contacts, and the block's spheres are kicked (:func:`kick_spheres`, vectorised).
    ``x``, ``cpos``, ``cquat``, ``v``, ``w``, ``h``, ``cL``, ``cforce``, ``ctorque`` are flat views of ``sx``, ``cpos``,
    ``cquat``, ``cvel``, ``cw``, ``wht``, ``cL``, ``cforce`` and ``ctorque`` (made by the caller, as for
    pair_forces_spheres); the kick writes the velocities through ``v`` too (the arrays of a parallel region are
    marked noalias: not through a second view of them). ``pbuf`` (threads, WALL_COLUMNS PAIR_CHUNK), ``ibuf``
    (threads, PAIR_CHUNK): the threads' scratch.

    ``drift``: each block then goes on to the next step's half kick, drift and placement of its spheres
    (integrate.kick_drift_place_block, as integrate.kick_drift_place_spheres steps them) while its data are in
    its thread's cache, and writes its row of the next step's rebuild and near list check (integrate.near_keys_block
    into ``keys``, with the walls' displacement ``wdisp`` at that step). ``inertia``, ``sx_build``, ``box``,
    ``near_disp``: flat views of cinertia, sx_build, cbox and near_disp. The clumps the vectorised pass leaves to the
    general code are counted in ``keys``, for the caller (integrate.kick_drift_left).
    """
    hdt = 0.5 * dt
    for blk in prange(WALL_BLOCKS):
        tid = 0 if _SERIAL else get_thread_id()
        buf = pbuf[tid]
        rows = ibuf[tid]
        s0 = row_block(tstart, blk, WALL_BLOCKS)
        s1 = row_block(tstart, blk + 1, WALL_BLOCKS)
        end = wall_start[s1]
        # the chunk of slots in buf: cq .. cend - 1
        cq = cend = wall_start[s0]
        for s in range(s0, s1):
            f0, f1, f2, t0, t1, t2 = _j_sums(s, sf, st, tstart, tlist, pair_f, pair_tj)
            ed = ef = er = ew = 0.0
            for q in range(wall_start[s], wall_start[s + 1]):
                if q >= cend:
                    n = min(PAIR_CHUNK, end - q)
                    fill = s
                    for k in range(n):
                        while wall_start[fill + 1] <= q + k:
                            fill += 1
                        rows[k] = fill
                    if _all_planes(q, n, wall_k, wall_type):
                        sphere_walls_chunk_planes(uint64(q), uint64(n), rows, x, sr, smat, cpos, v, w, cwn, cmass,
                                                  wall_k, h, wact, wall_type, wall_body, wall_mat, wall_geom, body_rot,
                                                  body_pivot0, body_pivot, body_vel, body_omega, buf, E_star, G_star,
                                                  beta, mu_s, mu_r, model, clip, dt)
                    else:
                        sphere_walls_chunk(uint64(q), uint64(n), rows, x, sr, smat, cpos, v, w, cwn, cmass, wall_k, h,
                                           wact, wall_type, wall_body, wall_mat, wall_geom, body_rot, body_pivot0,
                                           body_pivot, body_vel, body_omega, buf, E_star, G_star, beta, mu_s, mu_r,
                                           model, clip, dt)
                    cq = q
                    cend = q + n
                if wact[q] == 0:
                    continue
                k = q - cq
                f0 += buf[k]
                f1 += buf[PAIR_CHUNK + k]
                f2 += buf[2 * PAIR_CHUNK + k]
                t0 += buf[3 * PAIR_CHUNK + k]
                t1 += buf[4 * PAIR_CHUNK + k]
                t2 += buf[5 * PAIR_CHUNK + k]
                ed += buf[6 * PAIR_CHUNK + k]
                ef += buf[7 * PAIR_CHUNK + k]
                er -= buf[8 * PAIR_CHUNK + k]
                ew += buf[9 * PAIR_CHUNK + k]
            _row_sums(s, sf, st, esph, f0, f1, f2, t0, t1, t2, ed, ef, er)
            esph[s, 3] += ew
            # the contact sums, for kick_spheres
            cforce[3 * s] = f0
            cforce[3 * s + 1] = f1
            cforce[3 * s + 2] = f2
            ctorque[3 * s] = t0
            ctorque[3 * s + 1] = t1
            ctorque[3 * s + 2] = t2
        kick_spheres(uint64(s0), uint64(s1), x, cpos, cquat, v, cmass, cL, cforce, ctorque, hdt, gx, gy, gz)
        if drift:
            left = kick_drift_place_block(s0, s1, dt, cpos, cquat, v, cL, cmass, inertia, cforce, ctorque, w, cwn, x,
                                          sx_build, cdisp, box)
            near_keys_block(blk, s0, s1, left, cdisp, box, cclear, wdisp, near_disp, keys)
