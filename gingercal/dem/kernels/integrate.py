"""Clump integrator kernels: velocity Verlet for translation, kick / NO_SQUISH free rotation / kick for rotation.

One step is: half kick of v and of the body-frame angular momentum L (with the forces and torques
of the previous step), drift of x and free rotation of (q, L) over dt, sphere positions (these in
one pass, :func:`kick_drift_place`), new forces, gather per clump and half kick (one pass too,
``forces.sphere_forces_kick``).  The rotational part is the symplectic splitting of Miller et al.
(2002): torques kick the world angular momentum, the free body rotates exactly flow by flow.
"""

from __future__ import annotations

import math

from numba import njit, prange, uint64

from gingercal.dem.kernels.fmath import U1, U2, U3, U4, U5, from_key, order_key
from gingercal.dem.kernels.rotation import (
    SMALL_ANGLE,
    free_rotation,
    isotropic_turn,
    quat_rotate,
    quat_rotate_inv,
    renormalised,
    series_cos_sinc,
)
from gingercal.numba_config import NJIT, NJIT_PARALLEL, noalias


@njit(**NJIT, inline="always")
def _place_clump(c, q0, q1, q2, q3, cpos, cL, cinertia, cw, cwn, csph, clump_start, soffset, sx, sx_build, cdisp,
                 cbox):
    # world angular velocity of clump c and its inverse length, its sphere centres, their largest
    # squared displacement since the last build and the bounding box of their displacement vectors
    # (cbox: lower corner 0:3, upper 3:6) (inlined into the loops over clumps: no call, no reference counts)
    w0, w1, w2 = quat_rotate(q0, q1, q2, q3, cL[c, 0] / cinertia[c, 0], cL[c, 1] / cinertia[c, 1],
                             cL[c, 2] / cinertia[c, 2])
    cw[c, 0] = w0
    cw[c, 1] = w1
    cw[c, 2] = w2
    ww = w0 * w0 + w1 * w1 + w2 * w2
    # 1/|ω|, read by every contact of the clump (the constant-torque rolling direction ω̂): once per clump
    cwn[c] = 1.0 / math.sqrt(ww) if ww > 0.0 else 0.0
    if csph[c]:
        # a sphere at its centre of mass: its centre is the clump's position, no rotation of an offset
        s = clump_start[c]
        d0 = cpos[c, 0] - sx_build[s, 0]
        d1 = cpos[c, 1] - sx_build[s, 1]
        d2 = cpos[c, 2] - sx_build[s, 2]
        sx[s, 0] = cpos[c, 0]
        sx[s, 1] = cpos[c, 1]
        sx[s, 2] = cpos[c, 2]
        cdisp[c] = d0 * d0 + d1 * d1 + d2 * d2
        cbox[c, 0] = cbox[c, 3] = d0
        cbox[c, 1] = cbox[c, 4] = d1
        cbox[c, 2] = cbox[c, 5] = d2
        return
    best = 0.0
    lo0 = lo1 = lo2 = math.inf
    hi0 = hi1 = hi2 = -math.inf
    for s in range(clump_start[c], clump_start[c + 1]):
        o0, o1, o2 = quat_rotate(q0, q1, q2, q3, soffset[s, 0], soffset[s, 1], soffset[s, 2])
        sx[s, 0] = cpos[c, 0] + o0
        sx[s, 1] = cpos[c, 1] + o1
        sx[s, 2] = cpos[c, 2] + o2
        d0 = sx[s, 0] - sx_build[s, 0]
        d1 = sx[s, 1] - sx_build[s, 1]
        d2 = sx[s, 2] - sx_build[s, 2]
        best = max(best, d0 * d0 + d1 * d1 + d2 * d2)
        lo0 = min(lo0, d0)
        lo1 = min(lo1, d1)
        lo2 = min(lo2, d2)
        hi0 = max(hi0, d0)
        hi1 = max(hi1, d1)
        hi2 = max(hi2, d2)
    cdisp[c] = best
    cbox[c, 0] = lo0
    cbox[c, 1] = lo1
    cbox[c, 2] = lo2
    cbox[c, 3] = hi0
    cbox[c, 4] = hi1
    cbox[c, 5] = hi2


@njit(**NJIT, inline="always")
def _kick_drift_place_clump(c, h, dt, cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, cw, cwn, csph,
                            clump_start, soffset, sx, sx_build, cdisp, cbox):
    # one clump of kick_drift_place (inlined: no call, no reference counts)
    im = h / cmass[c]
    for k in range(3):
        cvel[c, k] += im * cforce[c, k]
        cpos[c, k] += dt * cvel[c, k]
    q0 = cquat[c, 0]
    q1 = cquat[c, 1]
    q2 = cquat[c, 2]
    q3 = cquat[c, 3]
    tb0, tb1, tb2 = quat_rotate_inv(q0, q1, q2, q3, ctorque[c, 0], ctorque[c, 1], ctorque[c, 2])
    q0, q1, q2, q3, L0, L1, L2 = free_rotation(q0, q1, q2, q3, cL[c, 0] + h * tb0, cL[c, 1] + h * tb1,
                                               cL[c, 2] + h * tb2, cinertia[c, 0], cinertia[c, 1],
                                               cinertia[c, 2], dt)
    cquat[c, 0] = q0
    cquat[c, 1] = q1
    cquat[c, 2] = q2
    cquat[c, 3] = q3
    cL[c, 0] = L0
    cL[c, 1] = L1
    cL[c, 2] = L2
    _place_clump(c, q0, q1, q2, q3, cpos, cL, cinertia, cw, cwn, csph, clump_start, soffset, sx, sx_build, cdisp,
                 cbox)


@njit(**NJIT_PARALLEL)
def kick_drift_place(cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, dt, cw, cwn, csph, clump_start, soffset,
                     sx, sx_build, cdisp, cbox):
    """Half kick with the stored force / world torque, drift, free rotation (in place), then the
    clump's sphere centres as :func:`place_spheres` (one pass over the clumps instead of two)."""
    n = cpos.shape[0]
    h = 0.5 * dt
    for c in prange(n):
        _kick_drift_place_clump(c, h, dt, cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, cw, cwn, csph,
                                clump_start, soffset, sx, sx_build, cdisp, cbox)


#: Blocks of clumps of :func:`kick_drift_place_spheres` (contiguous ranges; prange shares them out).
SPHERE_BLOCKS = 16


@njit(**NJIT, inline="always")
def _kick_drift_place_spheres(lo, hi, dt, x, q, v, L, m, inertia, f, t, w, wn, sx, sx_build, disp, box):
    # _kick_drift_place_clump for the clumps lo..hi-1 (uint64) of one isotropic sphere at its centre of mass, on
    # flat views (x[3 c + k], q[4 c + k], box[6 c + k]), written to vectorise: no branch but selects, the
    # rotation angle's Taylor series only (cos_sinc's branch for |x| < SMALL_ANGLE).  A clump whose half angle
    # is not small keeps its v, x, q and L, with disp[c] = -1 (its w, wn, sx and box are overwritten):
    # kick_drift_place_spheres then steps it with the general code, which writes those four and reads none.
    # The same operations in the same order as the general code: bit-identical results.  Returns the number of
    # clumps left.
    h = 0.5 * dt
    left = 0
    for c in range(lo, hi):
        c3 = c + c + c
        c4 = c3 + c
        c6 = c3 + c3
        im = h / m[c]
        v0 = v[c3] + im * f[c3]
        v1 = v[c3 + U1] + im * f[c3 + U1]
        v2 = v[c3 + U2] + im * f[c3 + U2]
        x0 = x[c3] + dt * v0
        x1 = x[c3 + U1] + dt * v1
        x2 = x[c3 + U2] + dt * v2
        q0 = q[c4]
        q1 = q[c4 + U1]
        q2 = q[c4 + U2]
        q3 = q[c4 + U3]
        tb0, tb1, tb2 = quat_rotate_inv(q0, q1, q2, q3, t[c3], t[c3 + U1], t[c3 + U2])
        L0 = L[c3] + h * tb0
        L1 = L[c3 + U1] + h * tb1
        L2 = L[c3 + U2] + h * tb2
        # free_rotation of an isotropic body: _isotropic_rotation, the series of cos_sinc
        iI = 1.0 / inertia[c3]
        w0 = L0 * iI
        w1 = L1 * iI
        w2 = L2 * iI
        ww = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        xa = 0.5 * dt * ww
        small = abs(xa) < SMALL_ANGLE
        left += 0 if small else 1
        cs, sc = series_cos_sinc(xa)
        p0, p1, p2, p3 = isotropic_turn(q0, q1, q2, q3, w0, w1, w2, dt, cs, sc)
        if ww == 0.0:
            p0 = q0
            p1 = q1
            p2 = q2
            p3 = q3
        p0, p1, p2, p3 = renormalised(p0, p1, p2, p3)
        # _place_clump: the world angular velocity R(q) L / I, 1/|ω|, the sphere at the clump's position
        o0, o1, o2 = quat_rotate(p0, p1, p2, p3, L0 / inertia[c3], L1 / inertia[c3 + U1], L2 / inertia[c3 + U2])
        oo = o0 * o0 + o1 * o1 + o2 * o2
        on = 1.0 / math.sqrt(oo)
        if not oo > 0.0:
            on = 0.0
        d0 = x0 - sx_build[c3]
        d1 = x1 - sx_build[c3 + U1]
        d2 = x2 - sx_build[c3 + U2]
        # every slot is stored (selects, no branch), so that the stores stay whole vectors: stored under the mask
        # they were AVX-512 scatters, and the loop took 1.2-1.5x its time now (docs/engine.md, session 23)
        if not small:
            v0 = v[c3]
            v1 = v[c3 + U1]
            v2 = v[c3 + U2]
            x0 = x[c3]
            x1 = x[c3 + U1]
            x2 = x[c3 + U2]
            p0 = q0
            p1 = q1
            p2 = q2
            p3 = q3
            L0 = L[c3]
            L1 = L[c3 + U1]
            L2 = L[c3 + U2]
        v[c3] = v0
        v[c3 + U1] = v1
        v[c3 + U2] = v2
        x[c3] = x0
        x[c3 + U1] = x1
        x[c3 + U2] = x2
        q[c4] = p0
        q[c4 + U1] = p1
        q[c4 + U2] = p2
        q[c4 + U3] = p3
        L[c3] = L0
        L[c3 + U1] = L1
        L[c3 + U2] = L2
        w[c3] = o0
        w[c3 + U1] = o1
        w[c3 + U2] = o2
        wn[c] = on
        sx[c3] = x0
        sx[c3 + U1] = x1
        sx[c3 + U2] = x2
        disp[c] = d0 * d0 + d1 * d1 + d2 * d2 if small else -1.0
        box[c6] = d0
        box[c6 + U1] = d1
        box[c6 + U2] = d2
        box[c6 + U3] = d0
        box[c6 + U4] = d1
        box[c6 + U5] = d2
    return left


@njit(**NJIT_PARALLEL)
def kick_drift_place_spheres(cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, dt, cw, cwn, csph, clump_start,
                             soffset, sx, sx_build, cdisp, cbox):
    """:func:`kick_drift_place` for a system whose clumps are all single spheres at their centres of mass with
    isotropic inertia (:func:`all_plain_spheres`; sphere c is then clump c), bit-identical to it.

    Written for LLVM's loop vectoriser (numba_config, "vectorised kernels"): on the settled S2 pile of 2000
    spheres one thread takes ~0.5 of the time of the general kernel (AVX-512 here; docs/engine.md).  The rare
    clump that turns by more than 2 SMALL_ANGLE in a step goes through the general code afterwards, in its
    block.
    """
    n = cpos.shape[0]
    h = 0.5 * dt
    x = cpos.reshape(-1)
    q = cquat.reshape(-1)
    v = cvel.reshape(-1)
    L = cL.reshape(-1)
    inertia = cinertia.reshape(-1)
    f = cforce.reshape(-1)
    t = ctorque.reshape(-1)
    w = cw.reshape(-1)
    s = sx.reshape(-1)
    s0 = sx_build.reshape(-1)
    box = cbox.reshape(-1)
    for b in prange(SPHERE_BLOCKS):
        lo = (b * n) // SPHERE_BLOCKS
        hi = ((b + 1) * n) // SPHERE_BLOCKS
        if _kick_drift_place_spheres(uint64(lo), uint64(hi), dt, x, q, v, L, cmass, inertia, f, t, w, cwn, s, s0, cdisp,
                                     box) > 0:
            _left_to_general(lo, hi, h, dt, cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, cw, cwn, csph,
                             clump_start, soffset, sx, sx_build, cdisp, cbox)


@njit(**NJIT, inline="always")
def _left_to_general(lo, hi, h, dt, cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, cw, cwn, csph, clump_start,
                     soffset, sx, sx_build, cdisp, cbox):
    # the clumps of lo .. hi - 1 that _kick_drift_place_spheres left (cdisp < 0) stepped by the general code
    for c in range(lo, hi):
        if cdisp[c] < 0.0:
            _kick_drift_place_clump(c, h, dt, cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, cw, cwn, csph,
                                    clump_start, soffset, sx, sx_build, cdisp, cbox)


@noalias
@njit(**NJIT)
def kick_drift_place_block(lo, hi, dt, x, q, v, L, m, inertia, f, t, w, wn, sx, sx_build, disp, box):
    """:func:`kick_drift_place_spheres`' vectorised pass for the spheres lo .. hi - 1 alone, on its flat views, for a
    kernel that steps its block of spheres on (forces.sphere_forces_kick_spheres): a function of its own, compiled
    with its arrays noalias, so that it vectorises wherever it is called.  Returns the clumps left to the general code
    (:func:`kick_drift_left`)."""
    return _kick_drift_place_spheres(uint64(lo), uint64(hi), dt, x, q, v, L, m, inertia, f, t, w, wn, sx, sx_build,
                                     disp, box)


@njit(**NJIT)
def kick_drift_left(cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, dt, cw, cwn, csph, clump_start, soffset,
                    sx, sx_build, cdisp, cbox):
    """The clumps :func:`kick_drift_place_block` left (``cdisp`` < 0), stepped by the general code, as
    :func:`kick_drift_place_spheres` steps them (serial: they are rare)."""
    _left_to_general(0, cpos.shape[0], 0.5 * dt, dt, cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, cw, cwn,
                     csph, clump_start, soffset, sx, sx_build, cdisp, cbox)


@njit(**NJIT)
def all_plain_spheres(csph, cinertia):
    """Whether every clump is one sphere at its centre of mass with equal principal moments (the case of
    :func:`kick_drift_place_spheres`)."""
    for c in range(csph.shape[0]):
        if not csph[c] or cinertia[c, 0] != cinertia[c, 1] or cinertia[c, 1] != cinertia[c, 2]:
            return False
    return True


@njit(**NJIT_PARALLEL)
def place_spheres(cpos, cquat, cL, cinertia, cw, cwn, csph, clump_start, soffset, sx, sx_build, cdisp, cbox):
    """World sphere centres, world angular velocities of the clumps (``cw``) and their inverse lengths
    (``cwn``, 0 at rest), each clump's largest squared sphere displacement since the last
    neighbour-list build (``cdisp``, m²) and the bounding box of its spheres' displacement vectors
    (``cbox`` (n, 6): lower corner, upper corner, m).  ``csph[c]`` = 1 marks a clump of one sphere at its
    centre of mass (its centre is the clump's position)."""
    n = cpos.shape[0]
    for c in prange(n):
        _place_clump(c, cquat[c, 0], cquat[c, 1], cquat[c, 2], cquat[c, 3], cpos, cL, cinertia, cw, cwn, csph,
                     clump_start, soffset, sx, sx_build, cdisp, cbox)


@njit(**NJIT)
def needs_rebuild(cdisp, cbox, cclear, wdisp, skin):
    """Whether a sphere pair or a sphere and a wall element not in the lists since the last build can touch now.

    Two spheres farther apart than their radii and the skin at the build have approached by at most
    |Δ_i - Δ_j| since, bounded by twice the largest displacement and by the diagonal of the box of all
    displacement vectors (a column falling as one has moved far but not closer: no rebuild).  A
    sphere of clump c and a wall element it did not list are ``cclear[c]`` (>= skin) apart at the
    build (``neighbours.clump_clearance``), and have approached by at most the sphere's displacement
    and the wall's (``wdisp``).  Serial: exact and order-free.
    """
    best = 0.0
    lo0 = lo1 = lo2 = math.inf
    hi0 = hi1 = hi2 = -math.inf
    wall = False
    for c in range(cdisp.shape[0]):
        d = cdisp[c]
        best = max(best, d)
        lo0 = min(lo0, cbox[c, 0])
        lo1 = min(lo1, cbox[c, 1])
        lo2 = min(lo2, cbox[c, 2])
        hi0 = max(hi0, cbox[c, 3])
        hi1 = max(hi1, cbox[c, 4])
        hi2 = max(hi2, cbox[c, 5])
        room = cclear[c] - wdisp
        if room <= 0.0 or d > room * room:
            wall = True
    if wall:
        return True
    e0 = hi0 - lo0
    e1 = hi1 - lo1
    e2 = hi2 - lo2
    rel = min(4.0 * best, e0 * e0 + e1 * e1 + e2 * e2)  # squared bound of |Δ_i - Δ_j|
    return rel > skin * skin


#: Columns of a block's row of near_keys (needs_rebuild_keys): the wall flag and the 14 order keys of _near_scan_keys
#: (columns 0 .. NEAR_LEFT - 1), then the count of the block's clumps that the vectorised integrator left to the
#: general code (column NEAR_LEFT)
NEAR_LEFT = 15
NEAR_KEYS = NEAR_LEFT + 1
# how each of those columns reduces over blocks: 0 or (the wall flag), 1 the largest key, -1 the least
_KEY_REDUCE = (0, 1, -1, -1, -1, 1, 1, 1, 1, -1, -1, -1, 1, 1, 1)


@noalias
@njit(**NJIT)
def _near_scan_keys(lo, hi, cdisp, box, cclear, wdisp, near_disp):
    # needs_rebuild_near's pass over the spheres lo .. hi - 1 (flat views of cbox and near_disp), written for the loop
    # vectoriser: the minima and maxima are reduced as order keys (fmath.order_key, exact, so that blocks reduced
    # apart and then together give the same keys), the wall flag as an integer
    big = order_key(math.inf)
    small = order_key(-math.inf)
    best = nbest = order_key(0.0)
    lo0 = lo1 = lo2 = nlo0 = nlo1 = nlo2 = big
    hi0 = hi1 = hi2 = nhi0 = nhi1 = nhi2 = small
    wall = 0
    for c in range(uint64(lo), uint64(hi)):
        c3 = c * U3
        c6 = c3 + c3
        d = cdisp[c]
        k = order_key(d)
        best = k if k > best else best
        b0 = box[c6]
        b1 = box[c6 + U1]
        b2 = box[c6 + U2]
        k = order_key(b0)
        lo0 = k if k < lo0 else lo0
        k = order_key(b1)
        lo1 = k if k < lo1 else lo1
        k = order_key(b2)
        lo2 = k if k < lo2 else lo2
        k = order_key(box[c6 + U3])
        hi0 = k if k > hi0 else hi0
        k = order_key(box[c6 + U4])
        hi1 = k if k > hi1 else hi1
        k = order_key(box[c6 + U5])
        hi2 = k if k > hi2 else hi2
        room = cclear[c] - wdisp
        wall |= 1 if (room <= 0.0) | (d > room * room) else 0
        e0 = b0 - near_disp[c3]
        e1 = b1 - near_disp[c3 + U1]
        e2 = b2 - near_disp[c3 + U2]
        k = order_key(e0 * e0 + e1 * e1 + e2 * e2)
        nbest = k if k > nbest else nbest
        k = order_key(e0)
        nlo0 = k if k < nlo0 else nlo0
        nhi0 = k if k > nhi0 else nhi0
        k = order_key(e1)
        nlo1 = k if k < nlo1 else nlo1
        nhi1 = k if k > nhi1 else nhi1
        k = order_key(e2)
        nlo2 = k if k < nlo2 else nlo2
        nhi2 = k if k > nhi2 else nhi2
    return wall, best, lo0, lo1, lo2, hi0, hi1, hi2, nbest, nlo0, nlo1, nlo2, nhi0, nhi1, nhi2


#: needs_rebuild_near's and needs_rebuild_keys' answer, plus the near list's 0 or 1, when the pair bound fired but
#: stays below ``far`` and no wall is within reach: the spheres' rebuild is left to the local rule (local_pair_spans)
PAIR_LOCAL = 4


@njit(**NJIT, inline="always")
def _near_decision(wall, best, lo0, lo1, lo2, hi0, hi1, hi2, nbest, nlo0, nlo1, nlo2, nhi0, nhi1, nhi2, skin, margin,
                   far):
    # needs_rebuild_near's decision from the keys of all the spheres
    if wall:
        return 2
    e0 = from_key(hi0) - from_key(lo0)
    e1 = from_key(hi1) - from_key(lo1)
    e2 = from_key(hi2) - from_key(lo2)
    g = min(4.0 * from_key(best), e0 * e0 + e1 * e1 + e2 * e2)
    local = 0
    if g > skin * skin:
        # (far > skin: the local rule is on; not g <= far^2: NaN rebuilds too)
        if not (far > skin) or not (g <= far * far):
            return 2
        local = PAIR_LOCAL
    n0 = from_key(nhi0) - from_key(nlo0)
    n1 = from_key(nhi1) - from_key(nlo1)
    n2 = from_key(nhi2) - from_key(nlo2)
    lim = 0.99 * margin
    return local + (1 if min(4.0 * from_key(nbest), n0 * n0 + n1 * n1 + n2 * n2) > lim * lim else 0)


@njit(**NJIT)
def needs_rebuild_near(cdisp, cbox, cclear, wdisp, skin, near_disp, margin, far=0.0):
    """:func:`needs_rebuild` (2: the same decision) or else whether two spheres may have approached by 0.99
    ``margin`` or more since the near list was made (1; 0: neither), for a system of single spheres at their
    clumps' centres, whose ``cbox`` rows are their displacement vectors since the last build twice: their
    displacement since the near list is ``cbox[c, :3] - near_disp[c]`` (``near_disp`` written by stepper.near_list;
    the same bound of the approach, 1 % kept against round-off).  One vectorised pass for both (~0.4 of the serial loop's time).

    ``far`` > ``skin`` (the local rule, :func:`local_pair_spans`): when the pair bound exceeds the skin but not
    ``far`` and no wall is within reach, PAIR_LOCAL plus the near list's 1 or 0 instead of 2.
    """
    k = _near_scan_keys(0, cdisp.shape[0], cdisp, cbox.reshape(-1), cclear, wdisp, near_disp.reshape(-1))
    return _near_decision(k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9], k[10], k[11], k[12], k[13], k[14],
                          skin, margin, far)


@njit(**NJIT, inline="always")
def near_keys_block(row, lo, hi, left, cdisp, box, cclear, wdisp, near_disp, keys):
    """Row ``row`` of ``keys`` (NEAR_KEYS columns, int64) for the spheres lo .. hi - 1: the keys of
    :func:`needs_rebuild_near`'s pass over them, and ``left`` (clumps the vectorised integrator left to the general
    code: their keys are not computed, and :func:`needs_rebuild_keys` refuses the rows)."""
    keys[row, NEAR_LEFT] = left
    if left > 0:
        return
    k = _near_scan_keys(lo, hi, cdisp, box, cclear, wdisp, near_disp)
    for c in range(NEAR_LEFT):
        keys[row, c] = k[c]


@njit(**NJIT, inline="always")
def _reduce_key(c, a, b):
    # column c's keys a and b reduced (_KEY_REDUCE)
    r = _KEY_REDUCE[c]
    if r == 0:
        return a | b
    return max(a, b) if r > 0 else min(a, b)


@njit(**NJIT)
def needs_rebuild_keys(keys, skin, margin, far=0.0):
    """:func:`needs_rebuild_near`'s decision (``far`` as there) from the rows of :func:`near_keys_block` of blocks that
    together cover every sphere once (the same decision: the keys reduce exactly in any grouping); the rows are
    reduced into row 0. -1 when a block has clumps left to the general integrator (its keys are not there: call
    needs_rebuild_near)."""
    for b in range(keys.shape[0]):
        if keys[b, NEAR_LEFT] > 0:
            return -1
    for b in range(1, keys.shape[0]):
        for c in range(NEAR_LEFT):
            keys[0, c] = _reduce_key(c, keys[0, c], keys[b, c])
    return _near_decision(keys[0, 0], keys[0, 1], keys[0, 2], keys[0, 3], keys[0, 4], keys[0, 5], keys[0, 6],
                          keys[0, 7], keys[0, 8], keys[0, 9], keys[0, 10], keys[0, 11], keys[0, 12], keys[0, 13],
                          keys[0, 14], skin, margin, far)


#: Units of the local rule's displacement boxes (local_pair_spans): the skin / 2^LOCAL_BITS, rounded outward
LOCAL_BITS = 20
#: The largest displacement the boxes hold, in those units (a sphere moved farther: the rule gives up, a rebuild)
_LOCAL_LIMIT = float(1 << 30)
_EMPTY_LO = 2147483647
_EMPTY_HI = -2147483648


@njit(**NJIT)
def local_far(rmax, skin):
    """The gap, surface to surface, that two spheres of cubes that are not neighbours (local_pair_spans) had at the
    build at least: cubes of two cells, 2 (2 ``rmax`` + ``skin``), less the two radii, less 1e-9 of itself against
    the round-off of the cells' coordinates."""
    return (2.0 * rmax + 2.0 * skin) * (1.0 - 1e-9)


@njit(**NJIT)
def local_pair_spans(sx, sx_build, cell_xyz, grid, skin, boxes, occupied, lim2):
    """The local rebuild rule's measure: the largest squared diagonal of the union of the displacement boxes of two
    neighbouring cubes (or of one cube alone), in units of (``skin`` / 2^LOCAL_BITS)^2; it stops as soon as it
    exceeds ``lim2`` (a rebuild is due) and is -1.0 when the rule cannot tell (no dense grid, the cubes do not fit
    ``boxes``, a displacement of 2^30 units or more, NaN): a rebuild.

    The global bound (:func:`needs_rebuild`) takes the approach of any two spheres to be at most twice the largest
    displacement since the build, or the diagonal of the box of all the displacement vectors: while the spheres
    pouring out of S2's cylinder move fast it reaches the skin in a few steps, although most spheres move with their
    neighbours. Here the spheres go into cubes of 2 x 2 x 2 cells of the rebuild's dense grid (``grid``, their cell
    coordinates ``cell_xyz`` as neighbours.bin_spheres wrote them at the build: edge H = 2 (2 r_max + skin)), each
    cube gets the box of its spheres' displacements ``sx - sx_build``, and two spheres the build did not list (at
    least the skin apart, surface to surface) can touch only if their displacements differ by more than the skin:
    for spheres of the same or of neighbouring cubes at most the diagonal of the union of the cubes' boxes. Spheres of
    cubes that are not neighbours were at least :func:`local_far` apart, and are left to the global bound against
    that gap (needs_rebuild_near's ``far``); the walls too.

    The boxes are integers in units of skin / 2^LOCAL_BITS, rounded outward by two units or more, in ``boxes``
    (int32, 6 a cube: the dense grid's ``cell_start``, free between rebuilds); ``occupied`` (int32, a slot a sphere:
    ``counts``, free too) lists the cubes that hold spheres. Serial: one pass over the spheres, one over the occupied
    cubes and their 13 forward neighbours.
    """
    m = sx.shape[0]
    cx = int(grid[5])
    cy = int(grid[6])
    if cx <= 0 or cy <= 0 or m == 0:
        return -1.0
    cz = int(grid[4]) // (cx * cy)
    nx = (cx + 1) >> 1
    ny = (cy + 1) >> 1
    nz = (cz + 1) >> 1
    if not (6 * nx * ny * nz <= boxes.shape[0]) or occupied.shape[0] < m:
        return -1.0
    for c in range(nx * ny * nz):
        c6 = 6 * c
        boxes[c6] = boxes[c6 + 1] = boxes[c6 + 2] = _EMPTY_LO
        boxes[c6 + 3] = boxes[c6 + 4] = boxes[c6 + 5] = _EMPTY_HI
    inv = float(1 << LOCAL_BITS) / skin
    nocc = 0
    bad = False
    for s in range(m):
        c = (cell_xyz[s, 0] >> 1) + nx * ((cell_xyz[s, 1] >> 1) + ny * (cell_xyz[s, 2] >> 1))
        c6 = 6 * c
        if boxes[c6] == _EMPTY_LO:
            occupied[nocc] = c
            nocc += 1
        u0 = (sx[s, 0] - sx_build[s, 0]) * inv
        u1 = (sx[s, 1] - sx_build[s, 1]) * inv
        u2 = (sx[s, 2] - sx_build[s, 2]) * inv
        bad |= not (abs(u0) < _LOCAL_LIMIT and abs(u1) < _LOCAL_LIMIT and abs(u2) < _LOCAL_LIMIT)
        # int() truncates toward zero, so int(u) - 2 <= floor(u) - 1 and int(u) + 2 >= ceil(u) + 1: the box rounded
        # outward by a unit at least (against the round-off of u); a sphere's first box is never empty's lo
        t0 = int(u0) if not bad else 0
        t1 = int(u1) if not bad else 0
        t2 = int(u2) if not bad else 0
        boxes[c6] = min(boxes[c6], t0 - 2)
        boxes[c6 + 1] = min(boxes[c6 + 1], t1 - 2)
        boxes[c6 + 2] = min(boxes[c6 + 2], t2 - 2)
        boxes[c6 + 3] = max(boxes[c6 + 3], t0 + 2)
        boxes[c6 + 4] = max(boxes[c6 + 4], t1 + 2)
        boxes[c6 + 5] = max(boxes[c6 + 5], t2 + 2)
    if bad:
        return -1.0
    widest = 0.0
    for q in range(nocc):
        c = occupied[q]
        a0 = c % nx
        a1 = (c // nx) % ny
        a2 = c // (nx * ny)
        a6 = 6 * c
        l0 = boxes[a6]
        l1 = boxes[a6 + 1]
        l2 = boxes[a6 + 2]
        h0 = boxes[a6 + 3]
        h1 = boxes[a6 + 4]
        h2 = boxes[a6 + 5]
        e0 = float(h0 - l0)
        e1 = float(h1 - l1)
        e2 = float(h2 - l2)
        w = e0 * e0 + e1 * e1 + e2 * e2
        # the 13 forward neighbours (1, 0, 0), (-1, 1, 0), (0, 1, 0), (1, 1, 0) and (d0, d1, 1) for d0, d1 in -1, 0, 1:
        # each pair of neighbouring cubes once
        for t in range(13):
            b0 = a0 + (1, -1, 0, 1, -1, 0, 1, -1, 0, 1, -1, 0, 1)[t]
            b1 = a1 + (0, 1, 1, 1, -1, -1, -1, 0, 0, 0, 1, 1, 1)[t]
            b2 = a2 + (0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1)[t]
            if b0 < 0 or b0 >= nx or b1 < 0 or b1 >= ny or b2 >= nz:
                continue
            b6 = 6 * (b0 + nx * (b1 + ny * b2))
            # an empty neighbour (lo the largest int32, hi the least) leaves the cube's own box
            e0 = float(max(h0, boxes[b6 + 3]) - min(l0, boxes[b6]))
            e1 = float(max(h1, boxes[b6 + 4]) - min(l1, boxes[b6 + 1]))
            e2 = float(max(h2, boxes[b6 + 5]) - min(l2, boxes[b6 + 2]))
            w = max(w, e0 * e0 + e1 * e1 + e2 * e2)
        widest = max(widest, w)
        if widest > lim2:
            return widest
    return widest


@noalias
@njit(**NJIT)
def max_speeds(v):
    """The largest |v_x|, |v_y| and |v_z| over the rows of ``v`` (a flat view of (n, 3) velocities), NaN if one is
    NaN: reduced as order keys (exact; the loop vectoriser widens integer maxima)."""
    k0 = k1 = k2 = order_key(0.0)
    for c in range(uint64(v.shape[0] // 3)):
        c3 = c * U3
        a = order_key(abs(v[c3]))
        k0 = a if a > k0 else k0
        a = order_key(abs(v[c3 + U1]))
        k1 = a if a > k1 else k1
        a = order_key(abs(v[c3 + U2]))
        k2 = a if a > k2 else k2
    return from_key(k0), from_key(k1), from_key(k2)


@njit(**NJIT)
def move_wall_bodies(body_rot, body_pivot, body_vel, body_omega, dt):
    """Advance each wall body: translate its pivot by v dt, rotate by Ω dt about the pivot (Rodrigues)."""
    for b in range(body_rot.shape[0]):
        for k in range(3):
            body_pivot[b, k] += dt * body_vel[b, k]
        w0 = body_omega[b, 0]
        w1 = body_omega[b, 1]
        w2 = body_omega[b, 2]
        w = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if w == 0.0:
            continue
        th = w * dt
        k0 = w0 / w
        k1 = w1 / w
        k2 = w2 / w
        cth = math.cos(th)
        sth = math.sin(th)
        oc = 1.0 - cth
        r00 = cth + k0 * k0 * oc
        r01 = k0 * k1 * oc - k2 * sth
        r02 = k0 * k2 * oc + k1 * sth
        r10 = k1 * k0 * oc + k2 * sth
        r11 = cth + k1 * k1 * oc
        r12 = k1 * k2 * oc - k0 * sth
        r20 = k2 * k0 * oc - k1 * sth
        r21 = k2 * k1 * oc + k0 * sth
        r22 = cth + k2 * k2 * oc
        for col in range(3):
            a = body_rot[b, 0, col]
            bb = body_rot[b, 1, col]
            cc = body_rot[b, 2, col]
            body_rot[b, 0, col] = r00 * a + r01 * bb + r02 * cc
            body_rot[b, 1, col] = r10 * a + r11 * bb + r12 * cc
            body_rot[b, 2, col] = r20 * a + r21 * bb + r22 * cc


@njit(**NJIT)
def wall_displacement(body_rot, body_pivot, build_rot, build_pivot, reach):
    """Upper bound of how far any wall surface point near the spheres moved since the last build, m."""
    best = 0.0
    for b in range(body_rot.shape[0]):
        d0 = body_pivot[b, 0] - build_pivot[b, 0]
        d1 = body_pivot[b, 1] - build_pivot[b, 1]
        d2 = body_pivot[b, 2] - build_pivot[b, 2]
        tr = 0.0
        for i in range(3):
            for k in range(3):
                tr += body_rot[b, i, k] * build_rot[b, i, k]
        cth = min(1.0, max(-1.0, 0.5 * (tr - 1.0)))
        disp = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + reach[b] * math.acos(cth)
        best = max(best, disp)
    return best
