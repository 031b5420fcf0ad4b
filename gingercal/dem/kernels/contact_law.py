"""The Hertz–Mindlin (no slip) contact law and the three rolling-resistance models, for one contact.

Exactly the law of docs/contact-law.md (the commercial code's defaults):

* Hertz normal force F_n^e = 4/3 E* sqrt(R*) δ^{3/2}, stiffness S_n = 2 E* sqrt(R* δ);
  damping F_n^d = -2 sqrt(5/6) β sqrt(S_n m*) v_n (Tsuji et al. 1992 form, β from e).
* Mindlin tangential spring S_t = 8 G* sqrt(R* δ) on the accumulated tangential displacement
  ξ (total-displacement form), damping η_t = -2 sqrt(5/6) β sqrt(S_t m*), Coulomb rule as
  LIGGGHTS' tangential history model: when S_t |ξ| > μ |F_n|, ξ is cut back to
  μ |F_n| / S_t and the tangential force is the spring force alone.
* Options (docs/contact-law.md): linear cohesion (attraction k_c π R* δ), anisotropic sliding
  friction (κ = μ_across / μ_along about each clump's long axis), and a restitution that depends
  on the impact speed (β of e_eff, :func:`effective_beta`).
* Rolling: ``cdt`` (own ω of each body, lever arm to its centre of mass), ``cdt_liggghts``
  (relative ω, R_r = R_i R_j / (R_i + R_j), the torque's twisting part removed), ``epsd``
  (Ai, Chen, Rotter & Ooi, Powder Technol. 206 (2011) 269, model C: k_r = 2.25 S_n μ_r² R_r²,
  |M^k| <= μ_r R_r F_n^e, damping η_r 2 sqrt(I_r k_r) off when fully mobilised).
"""

from __future__ import annotations

import math

from numba import njit

from gingercal.dem.kernels.fmath import fsqrt
from gingercal.numba_config import NJIT

SQRT56 = math.sqrt(5.0 / 6.0)
CDT, CDT_LIGGGHTS, EPSD = 0, 1, 2


@njit(**NJIT, inline="always")
def rotate_into_plane(x0, x1, x2, nx, ny, nz):
    """The tangential history (x0, x1, x2) rotated into the plane normal to unit n, keeping its length."""
    old2 = x0 * x0 + x1 * x1 + x2 * x2
    if old2 > 0.0:
        xn = x0 * nx + x1 * ny + x2 * nz
        x0 -= xn * nx
        x1 -= xn * ny
        x2 -= xn * nz
        new2 = x0 * x0 + x1 * x1 + x2 * x2
        if new2 > 0.0 and xn != 0.0:
            s = fsqrt(old2 / new2)
            x0 *= s
            x1 *= s
            x2 *= s
    return x0, x1, x2


@njit(**NJIT, inline="always")
def with_cohesion(kc, Rs, delta, nx, ny, nz, fx, fy, fz):
    """The force (fx, fy, fz) on body i plus the linear cohesion k_c π R* δ toward j, when k_c > 0 (Pa)."""
    if kc > 0.0:
        fc = kc * math.pi * Rs * delta
        fx += fc * nx
        fy += fc * ny
        fz += fc * nz
    return fx, fy, fz


@njit(**NJIT, inline="always")
def lever_torque(a, nx, ny, nz, fx, fy, fz):
    """Torque (a n) × F of the force F at a point a along the unit normal n from a sphere's centre."""
    return a * (ny * fz - nz * fy), a * (nz * fx - nx * fz), a * (nx * fy - ny * fx)


@njit(**NJIT, inline="always")
def hertz_mindlin(delta, nx, ny, nz, vx, vy, vz, Rs, ms, Es, Gs, beta, mu, clip, dt, x0, x1, x2):
    """Contact force on body i of a contact with overlap ``delta``.

    Parameters
    ----------
    delta : float, m, > 0
    nx, ny, nz : float
        Unit normal from body i toward body j.
    vx, vy, vz : float, m/s
        Velocity of the contact point of body i relative to that of body j.
    Rs, ms, Es, Gs : float
        R* (m), m* (kg), E* (Pa), G* (Pa).
    beta : float
        ln e / sqrt(ln² e + π²), <= 0.
    mu : float
        Sliding friction coefficient.
    clip : bool
        Clip the total normal force at zero.
    dt : float, s
    x0, x1, x2 : float, m
        The tangential history ξ of the contact (scalars, not an array row: array arguments to
        inner functions cost Numba a reference-count update per call).

    Returns
    -------
    fx, fy, fz : float, N      force on body i (the force on j is its opposite)
    fne : float, N             elastic normal force (>= 0), used by the rolling models
    e_damp : float, J          energy dissipated this step by normal and tangential damping
    e_fric : float, J          work absorbed this step by the tangential spring: the Coulomb sliding
                               loss plus the change of the stored Mindlin energy (the bookkeeping
                               subtracts the stored part, see Simulation.energy)
    x0, x1, x2 : float, m      the updated history
    """
    sq = fsqrt(Rs * delta)
    fne = 4.0 / 3.0 * Es * sq * delta
    vn = vx * nx + vy * ny + vz * nz  # rate of change of the overlap
    fnd = -2.0 * SQRT56 * beta * fsqrt(2.0 * Es * sq * ms) * vn
    fn = fne + fnd
    if clip and fn < 0.0:
        fn = 0.0
    e_damp = (fn - fne) * vn * dt
    # tangential relative velocity
    tx = vx - vn * nx
    ty = vy - vn * ny
    tz = vz - vn * nz
    x0, x1, x2 = rotate_into_plane(x0, x1, x2, nx, ny, nz)
    p0 = x0
    p1 = x1
    p2 = x2
    x0 += tx * dt
    x1 += ty * dt
    x2 += tz * dt
    St = 8.0 * Gs * sq
    eta = -2.0 * SQRT56 * beta * fsqrt(St * ms)
    xi2 = x0 * x0 + x1 * x1 + x2 * x2
    cap = mu * abs(fn)
    if St * St * xi2 > cap * cap:
        s = cap / (St * fsqrt(xi2))
        x0 *= s
        x1 *= s
        x2 *= s
        ftx = -St * x0
        fty = -St * x1
        ftz = -St * x2
    else:
        ftx = -St * x0 - eta * tx
        fty = -St * x1 - eta * ty
        ftz = -St * x2 - eta * tz
        e_damp += eta * (tx * tx + ty * ty + tz * tz) * dt
    # work absorbed by the spring part of the tangential force (stored or dissipated by sliding)
    # (midpoint of the step's spring displacement: exact for the stored energy while sticking)
    e_fric = St * (0.5 * (p0 + x0) * tx + 0.5 * (p1 + x1) * ty + 0.5 * (p2 + x2) * tz) * dt
    return -fn * nx + ftx, -fn * ny + fty, -fn * nz + ftz, fne, e_damp, e_fric, x0, x1, x2


@njit(**NJIT, inline="always")
def friction_factor(ax, ay, az, nx, ny, nz, tx, ty, tz, kappa):
    """Anisotropy factor f = κ^{-1/2} cos²θ + κ^{1/2} sin²θ of one body's long axis a and the slip direction t.

    θ is the angle in the tangent plane between t and a_t = a − (a·n) n; f = 1 when |a_t| < 1e-9
    (the axis along the normal) or t = 0.  κ = μ_across / μ_along; f along the axis is κ^{-1/2},
    across κ^{1/2}, so the geometric mean of the two coefficients stays μ.
    """
    an = ax * nx + ay * ny + az * nz
    bx = ax - an * nx
    by = ay - an * ny
    bz = az - an * nz
    b2 = bx * bx + by * by + bz * bz
    t2 = tx * tx + ty * ty + tz * tz
    if b2 < 1e-18 or t2 == 0.0:
        return 1.0
    bt = bx * tx + by * ty + bz * tz
    c2 = bt * bt / (b2 * t2)
    return c2 / math.sqrt(kappa) + math.sqrt(kappa) * (1.0 - c2)


@njit(**NJIT, inline="always")
def anisotropy_factor(nx, ny, nz, vx, vy, vz, dt, x0, x1, x2, kappa, aix, aiy, aiz, ajx, ajy, ajz, two_bodies):
    """Factor of μ_s of a contact with anisotropic friction (κ = μ_across / μ_along).

    The slip direction t is the trial spring displacement ξ of :func:`hertz_mindlin` (the history
    rotated into the tangent plane plus v_t Δt, the same operations), or the tangential velocity v_t
    when ξ = 0.  Returns f_i (at a wall, ``two_bodies`` False) or sqrt(f_i f_j) (two clumps), with
    ``ai``, ``aj`` the world long (body x) axes of the clumps; see :func:`friction_factor`.
    """
    vn = vx * nx + vy * ny + vz * nz
    tx = vx - vn * nx
    ty = vy - vn * ny
    tz = vz - vn * nz
    x0, x1, x2 = rotate_into_plane(x0, x1, x2, nx, ny, nz)
    x0 += tx * dt
    x1 += ty * dt
    x2 += tz * dt
    if x0 * x0 + x1 * x1 + x2 * x2 == 0.0:
        x0, x1, x2 = tx, ty, tz
    f = friction_factor(aix, aiy, aiz, nx, ny, nz, x0, x1, x2, kappa)
    if two_bodies:
        f = math.sqrt(f * friction_factor(ajx, ajy, ajz, nx, ny, nz, x0, x1, x2, kappa))
    return f


@njit(**NJIT)
def hertz_mindlin_ext(delta, nx, ny, nz, vx, vy, vz, Rs, ms, Es, Gs, beta, mu, clip, dt, x0, x1, x2,
                      kc, kappa, aix, aiy, aiz, ajx, ajy, ajz, two_bodies):
    """:func:`hertz_mindlin` with linear cohesion and anisotropic sliding friction, as the force kernels apply them.

    Extra parameters
    ----------------
    kc : float, Pa (J/m³)
        Linear cohesion energy density: while overlapping, the attraction k_c π R* δ (k_c times
        the Hertz contact area π a², a² = R* δ) is subtracted from the normal force.  The Coulomb
        cap and the returned ``fne`` use the repulsive part F_n^e + F_n^d only (docs/contact-law.md).
    kappa : float
        Friction anisotropy κ = μ_across / μ_along (1: isotropic, exactly :func:`hertz_mindlin`).
    aix, aiy, aiz, ajx, ajy, ajz : float
        World long (body x) axes of the clumps of bodies i and j (unit vectors).
    two_bodies : bool
        True between two clumps (μ f with f = sqrt(f_i f_j)); False at a wall (f = f_i).
    """
    if kappa != 1.0:
        mu = mu * anisotropy_factor(nx, ny, nz, vx, vy, vz, dt, x0, x1, x2, kappa, aix, aiy, aiz, ajx, ajy, ajz,
                                    two_bodies)
    fx, fy, fz, fne, e_damp, e_fric, x0, x1, x2 = hertz_mindlin(delta, nx, ny, nz, vx, vy, vz, Rs, ms, Es, Gs, beta,
                                                                mu, clip, dt, x0, x1, x2)
    # linear cohesion: attraction k_c A, A = π R* δ, toward body j; conservative (its energy is a
    # function of δ, −k_c π R* δ²/2, counted by the energy kernel)
    fx, fy, fz = with_cohesion(kc, Rs, delta, nx, ny, nz, fx, fy, fz)
    return fx, fy, fz, fne, e_damp, e_fric, x0, x1, x2


@njit(**NJIT, inline="always")
def effective_beta(e, v0, alpha, vref):
    """β of the speed-dependent restitution e_eff = clip(e (max(v0, 1e-3)/v_ref)^{-α}, 0.01, 0.99).

    ``v0`` (m/s) is the normal approach speed the contact recorded at its first step of overlap.
    """
    ee = e * (max(v0, 1e-3) / vref) ** (-alpha)
    ee = min(max(ee, 0.01), 0.99)
    le = math.log(ee)
    return le / math.sqrt(le * le + math.pi * math.pi)


@njit(**NJIT, inline="always")
def cdt_torque(mu_r, fne, arm, winv, wx, wy, wz):
    """The constant directional torque -μ_r F_n^e arm ω̂ on one body, ω̂ = ω · (1/|ω|) (``winv`` = 0 at rest).

    The force kernels pass each clump's 1/|ω| from ``cwn`` (computed once a step with ω);
    :func:`rolling_torque` computes it for its one contact.
    """
    s = -mu_r * fne * arm * winv
    return s * wx, s * wy, s * wz


@njit(**NJIT, inline="always")
def rolling_torque(model, mu_r, fne, nx, ny, nz, wix, wiy, wiz, wjx, wjy, wjz, arm_i, arm_j, Rr, Sn, Ir,
                   damping, dt, m0, m1, m2):
    """Rolling-resistance torques on bodies i and j.

    Parameters
    ----------
    model : int
        0 ``cdt``, 1 ``cdt_liggghts``, 2 ``epsd``.
    mu_r : float
        Rolling friction coefficient.
    fne : float, N
        Elastic normal force.
    nx, ny, nz : float
        Unit normal from i toward j.
    wi*, wj* : float, rad/s
        World angular velocities of the bodies (a wall's rotation rate for j at a wall).
    arm_i, arm_j : float, m
        Distance from the contact point to each body's centre of mass (``cdt``); arm_j < 0 for
        a wall (no torque on it).
    Rr : float, m
        Rolling radius R_i R_j / (R_i + R_j) of the member spheres (R_i at a wall).
    Sn : float, N/m
        Hertz normal stiffness 2 E* sqrt(R* δ) (``epsd``).
    Ir : float, kg m²
        Rolling inertia (``epsd``), see docs/contact-law.md.
    damping : float
        Fraction of critical rolling damping (``epsd``).
    m0, m1, m2 : float, N m
        The rolling spring moment of the contact (``epsd`` only).

    Returns
    -------
    tix, tiy, tiz, tjx, tjy, tjz : float, N m
    m0, m1, m2 : float, N m          the updated spring moment (unchanged by the other models)
    """
    if mu_r == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, m0, m1, m2
    if model == CDT:
        tj0 = tj1 = tj2 = 0.0
        w = math.sqrt(wix * wix + wiy * wiy + wiz * wiz)
        ti0, ti1, ti2 = cdt_torque(mu_r, fne, arm_i, 1.0 / w if w > 0.0 else 0.0, wix, wiy, wiz)
        if arm_j >= 0.0:
            w = math.sqrt(wjx * wjx + wjy * wjy + wjz * wjz)
            tj0, tj1, tj2 = cdt_torque(mu_r, fne, arm_j, 1.0 / w if w > 0.0 else 0.0, wjx, wjy, wjz)
        return ti0, ti1, ti2, tj0, tj1, tj2, m0, m1, m2
    rx = wix - wjx
    ry = wiy - wjy
    rz = wiz - wjz
    if model == CDT_LIGGGHTS:
        w = math.sqrt(rx * rx + ry * ry + rz * rz)
        if w == 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, m0, m1, m2
        # LIGGGHTS' rolling_model_cdt.h: ω̂_rel of the whole relative rotation, then the normal (twisting)
        # part of the torque removed, so the variant resists rolling only
        s = -mu_r * fne * Rr / w
        rn = s * (rx * nx + ry * ny + rz * nz)
        t0 = s * rx - rn * nx
        t1 = s * ry - rn * ny
        t2 = s * rz - rn * nz
        return t0, t1, t2, -t0, -t1, -t2, m0, m1, m2
    # epsd: rolling (not twisting) part of the relative rotation
    rn = rx * nx + ry * ny + rz * nz
    rx -= rn * nx
    ry -= rn * ny
    rz -= rn * nz
    old = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    if old > 0.0:
        mn = m0 * nx + m1 * ny + m2 * nz
        m0 -= mn * nx
        m1 -= mn * ny
        m2 -= mn * nz
        new = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        if new > 0.0:
            s = old / new
            m0 *= s
            m1 *= s
            m2 *= s
    kr = 2.25 * Sn * mu_r * mu_r * Rr * Rr
    m0 -= kr * rx * dt
    m1 -= kr * ry * dt
    m2 -= kr * rz * dt
    mmax = mu_r * Rr * fne
    mk = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    if mk > mmax:
        s = mmax / mk
        m0 *= s
        m1 *= s
        m2 *= s
        t0, t1, t2 = m0, m1, m2
    else:
        cr = damping * 2.0 * math.sqrt(Ir * kr)
        t0 = m0 - cr * rx
        t1 = m1 - cr * ry
        t2 = m2 - cr * rz
    return t0, t1, t2, -t0, -t1, -t2, m0, m1, m2
