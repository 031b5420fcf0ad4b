"""Verification scenes of rigid-body dynamics: free clump, tilted block, rolling, frictionless box, settled pile.

Each function returns rows of :class:`~gingercal.dem.verification.suite.Check`; references come from
:mod:`gingercal.dem.verification.analytic` (independent of the engine) or from conservation laws.
"""

from __future__ import annotations

import math

import numpy as np

from gingercal.dem.contact_params import MaterialTable, PairSpec, SolidSpec
from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import ClumpTemplate, assemble
from gingercal.dem.verification import analytic
from gingercal.dem.walls import Plane

G = 9.81
#: A soft particle and a steel wall: a long Rayleigh step keeps these scenes cheap.
SOFT = SolidSpec("soft", 1000.0, 1.0e7, 0.30)
STEEL = SolidSpec("steel", 7850.0, 2.0e11, 0.30)


def _check(test, quantity, ref, sim, err, tol, passed, source):
    from gingercal.dem.verification.suite import Check

    return Check(test, quantity, ref, sim, err, tol, bool(passed), source)


def _table(e: float, mu: float, mu_r: float) -> MaterialTable:
    return MaterialTable((SOFT, STEEL), {(0, 0): PairSpec(e, mu, mu_r), (0, 1): PairSpec(e, mu, mu_r)})


# -- free asymmetric body ---------------------------------------------------------------------


def free_clump(quick: bool) -> list:
    """A free asymmetric clump spinning near its intermediate axis for 1e5 steps.

    Energy and angular momentum must hold to 1e-6 relative; the intermediate-axis component must
    reverse (tennis-racket flip) at the interval of Jacobi's solution (Landau & Lifshitz §37).
    """
    inertia = np.array([1.0, 2.0, 3.0]) * 1e-6
    tpl = ClumpTemplate(np.array([[0.0, 0, 0], [0.012, 0, 0], [0, 0.006, 0]]), np.array([0.01, 0.006, 0.004]),
                        0.004, inertia)
    mats = _table(0.5, 0.5, 0.0)
    free = EngineSettings(gravity=(0.0, 0.0, 0.0), max_impact_speed=0.1)  # no contact in this scene
    probe = Simulation(assemble([tpl], [0], [[0.0, 0, 0]]), mats, [], free)
    dt = probe.dt
    # |ω| dt = 1e-3 rad per step: 1e5 steps is 100 rad, several flips
    w0 = np.array([0.01, 1.0, 0.02]) * (1e-3 / dt)
    sim = Simulation(assemble([tpl], [0], [[0.0, 0, 0]], omega_body=w0[None, :]), mats, [], free)
    inv = analytic.free_body_invariants(inertia, w0)
    L0 = sim.angular_momentum()
    chunk = 20
    nsteps = 100_000
    e_dev = l_dev = 0.0
    wy = []
    for _ in range(nsteps // chunk):
        sim.run(chunk)
        e_dev = max(e_dev, abs(sim.energy()["kinetic_rotational"] / inv["energy"] - 1.0))
        l_dev = max(l_dev, float(np.linalg.norm(sim.angular_momentum() - L0) / inv["angular_momentum"]))
        wy.append(sim.a["cL"][0, 1] / inertia[1])
    wy = np.array(wy)
    flips = np.nonzero(np.diff(np.sign(wy)))[0]
    t_flip = (flips + 1) * chunk * dt
    ref = analytic.intermediate_axis_flip(inertia, w0)
    name = "free asymmetric clump"
    src = "conservation laws; Jacobi's solution (analytic.intermediate_axis_flip)"
    rows = [
        _check(name, "energy, max relative deviation over 1e5 steps", 0.0, e_dev, e_dev, 1e-6, e_dev <= 1e-6, src),
        _check(name, "|L| vector, max relative deviation over 1e5 steps", 0.0, l_dev, l_dev, 1e-6, l_dev <= 1e-6, src),
        _check(name, "tennis-racket flips in 1e5 steps", ">= 1", str(len(flips)), None, ">= 1", len(flips) >= 1, src),
    ]
    if len(flips) >= 2:
        interval = float(np.mean(np.diff(t_flip)))
        err = abs(interval / ref["flip_interval"] - 1.0)
        rows.append(_check(name, "flip interval, s", ref["flip_interval"], interval, err, 0.01, err <= 0.01, src))
    t_end = sim.time
    w_ref = analytic.euler_free_body(inertia, w0, np.array([t_end]))[0]
    w_sim = sim.a["cL"][0] / inertia
    err = float(np.linalg.norm(w_sim - w_ref) / np.linalg.norm(w0))
    rows.append(_check(name, "body ω at 1e5 steps vs Euler's equations (rel.)", float(np.linalg.norm(w_ref)),
                       float(np.linalg.norm(w_sim)), err, 1e-3, err <= 1e-3, "analytic.euler_free_body (DOP853)"))
    return rows


# -- block on a slowly tilted plane -----------------------------------------------------------


def _flat_block(r: float, density: float) -> ClumpTemplate:
    # a 3 x 3 single layer of touching spheres: it can neither roll nor tip below tan θ = 2
    c = np.array([[i * 2 * r, j * 2 * r, 0.0] for i in (-1, 0, 1) for j in (-1, 0, 1)])
    ms = 4.0 / 3.0 * math.pi * r ** 3 * density
    i_s = 0.4 * ms * r ** 2
    inertia = np.array([np.sum(i_s + ms * (c[:, 1] ** 2 + c[:, 2] ** 2)),
                        np.sum(i_s + ms * (c[:, 0] ** 2 + c[:, 2] ** 2)),
                        np.sum(i_s + ms * (c[:, 0] ** 2 + c[:, 1] ** 2))])
    return ClumpTemplate(c, np.full(9, r), 9 * ms, inertia)


def tilted_block(quick: bool) -> list:
    """A flat 9-sphere block on a plane rotated slowly about a horizontal axis: sliding starts at tan θ = μ."""
    mu = 0.5
    r = 0.01
    theta0 = math.radians(20.0)
    rate = 0.02  # rad/s
    tpl = _flat_block(r, SOFT.density)
    q = [math.cos(theta0 / 2), 0.0, math.sin(theta0 / 2), 0.0]
    n = np.array([math.sin(theta0), 0.0, math.cos(theta0)])
    mats = _table(0.3, mu, 0.0)
    state = assemble([tpl], [0], [n * r * 0.999], quaternions=[q])
    plane = Plane((0.0, 0.0, 0.0), tuple(n), material=1)
    sim = Simulation(state, mats, [plane], EngineSettings(max_impact_speed=0.1))  # quasi-static
    sim.run_for(0.3)
    a = sim.a

    def along_slope() -> float:
        d = a["cpos"][0] - a["body_pivot"][0]
        return float((a["body_rot"][0].T @ d)[0] * math.cos(theta0) - (a["body_rot"][0].T @ d)[2] * math.sin(theta0))

    x0 = along_slope()
    sim.set_wall_motion(0, angular_velocity=(0.0, rate, 0.0))
    t_start = sim.time
    threshold = 1e-4  # m of sliding along the plane; the elastic creep of the contacts is ~1e-6 m
    theta_slide = math.nan
    chunk = 50
    limit = math.radians(32.0)
    while theta0 + rate * (sim.time - t_start) < limit:
        sim.run(chunk)
        if along_slope() - x0 > threshold:
            theta_slide = theta0 + rate * (sim.time - t_start)
            break
    ref = analytic.block_on_incline_critical_angle(mu)
    err = abs(math.degrees(theta_slide - ref)) if math.isfinite(theta_slide) else math.inf
    return [_check("block on tilting plane", "sliding onset angle, deg", math.degrees(ref), math.degrees(theta_slide),
                   err, 0.3, err <= 0.3, f"tan θ = μ = {mu} (analytic.block_on_incline_critical_angle); rotating wall "
                   f"{rate} rad/s, onset = {threshold * 1e3:g} mm of slip")]


# -- rolling sphere and clump -----------------------------------------------------------------


def _static_overlap(mass: float, r: float, E_star: float) -> float:
    # Hertz: m g = 4/3 E* sqrt(R) δ^{3/2}
    return (3.0 * mass * G / (4.0 * E_star * math.sqrt(r))) ** (2.0 / 3.0)


def rolling(quick: bool) -> list:
    """A sphere and a two-sphere clump rolling on a plane under each rolling model: deceleration, stopping distance."""
    mu_r = 0.1
    r = 0.01
    v0 = 0.3
    rows = []
    E_star = 1.0 / ((1 - SOFT.poisson_ratio ** 2) / SOFT.youngs_modulus + (1 - STEEL.poisson_ratio ** 2) / STEEL.youngs_modulus)
    sphere = ClumpTemplate.sphere(r, SOFT.density)
    ms = sphere.mass
    off = 0.6 * r
    dumb = ClumpTemplate(np.array([[0.0, -off, 0.0], [0.0, off, 0.0]]), np.array([r, r]), 2 * ms,
                         np.array([2 * (0.4 * ms * r * r + ms * off * off), 2 * 0.4 * ms * r * r,
                                   2 * (0.4 * ms * r * r + ms * off * off)]))
    for model in ("cdt", "cdt_liggghts", "epsd"):
        mats = _table(0.5, 0.8, mu_r)
        d_s = _static_overlap(ms, r, E_star)
        d_c = _static_overlap(ms, r, E_star)  # each sphere of the clump carries its own weight
        z = [r - d_s, r - d_c]
        arm_s = r - 0.5 * d_s
        arm_c = math.hypot(r - 0.5 * d_c, off)
        state = assemble([sphere, dumb], [0, 1], [[0.0, 0.0, z[0]], [0.0, 0.5, z[1]]])
        sim = Simulation(state, mats, [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material=1)],
                         EngineSettings(rolling_model=model, max_impact_speed=0.05))  # placed at rest: no impact
        # settle at rest first, so that no normal vibration modulates the rolling torque, then launch
        sim.run_for(0.05)
        x_start = sim.a["cpos"][:, 0].copy()
        sim.set_velocities([0, 1], [v0, 0.0, 0.0])
        sim.set_velocities([0], omega_world=[0.0, v0 / arm_s, 0.0])
        sim.set_velocities([1], omega_world=[0.0, v0 / (r - 0.5 * d_c), 0.0])
        t_launch = sim.time
        ref_s = analytic.rolling_sphere_stop(v0, mu_r, model, r, G, overlap=0.5 * d_s)
        lever = arm_c if model == "cdt" else r
        # the clump: I_yy / (M r²) = 0.4; its torque lever is the contact-to-centre distance (cdt) or r
        ref_c = analytic.rolling_sphere_stop(v0, mu_r * lever / r, "cdt_liggghts", r, G, inertia_factor=0.4)
        t_stop = max(ref_s["stopping_time"], ref_c["stopping_time"])
        chunk = 20
        ts, vs, xs = [], [], []
        while sim.time - t_launch < 1.3 * t_stop:
            sim.run(chunk)
            ts.append(sim.time - t_launch)
            vs.append(sim.a["cvel"][:, 0].copy())
            xs.append(sim.a["cpos"][:, 0] - x_start)
        ts, vs, xs = np.array(ts), np.array(vs), np.array(xs)
        for k, (label, ref) in enumerate((("sphere", ref_s), ("2-sphere clump", ref_c))):
            tsk = ref["stopping_time"]
            sel = (ts > 0.2 * tsk) & (ts < 0.8 * tsk)
            decel = -float(np.polyfit(ts[sel], vs[sel, k], 1)[0])
            stopped = np.nonzero(vs[:, k] <= 1e-3 * v0)[0]
            dist = float(xs[stopped[0], k]) if stopped.size else math.nan
            name = f"rolling {label}, {model}"
            src = f"analytic.rolling_sphere_stop ({ref['convention'] if k == 0 else 'lever arm ' + format(lever, '.5g') + ' m'})"
            e1 = abs(decel / ref["deceleration"] - 1)
            e2 = abs(dist / ref["stopping_distance"] - 1) if math.isfinite(dist) else math.inf
            rows += [_check(name, "deceleration, m/s²", ref["deceleration"], decel, e1, 0.01, e1 <= 0.01, src),
                     _check(name, "stopping distance, m", ref["stopping_distance"], dist, e2, 0.01, e2 <= 0.01, src)]
    return rows


# -- undamped frictionless box -----------------------------------------------------------------


def _box_walls(half: float) -> list:
    return [Plane((0.0, 0.0, -half), (0, 0, 1), 1), Plane((0.0, 0.0, half), (0, 0, -1), 1),
            Plane((-half, 0.0, 0.0), (1, 0, 0), 1), Plane((half, 0.0, 0.0), (-1, 0, 0), 1),
            Plane((0.0, -half, 0.0), (0, 1, 0), 1), Plane((0.0, half, 0.0), (0, -1, 0), 1)]


def frictionless_box(quick: bool, n_side: int = 10, nsteps: int = 100_000) -> list:
    """1000 elastic (e = 1), frictionless spheres in a closed box: total energy drift below 0.1 % over 1e5 steps."""
    from gingercal.dem.state import spheres

    r = 0.005
    spacing = 2.6 * r
    rng = np.random.default_rng(20261214)
    g = (np.arange(n_side) - (n_side - 1) / 2) * spacing
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pos += rng.uniform(-0.1 * r, 0.1 * r, pos.shape)
    vel = rng.normal(0.0, 0.1, pos.shape)
    half = n_side * spacing / 2 + 0.5 * r
    mats = _table(1.0, 0.0, 0.0)
    sim = Simulation(spheres(pos, r, SOFT.density, velocities=vel), mats, _box_walls(half),
                     EngineSettings(gravity=(0.0, 0.0, 0.0), time_step_fraction=0.1, max_impact_speed=0.4))
    e0 = sim.energy()["total"]
    dev = 0.0
    for _ in range(100):
        sim.run(nsteps // 100)
        dev = max(dev, abs(sim.energy()["total"] / e0 - 1.0))
    return [_check(f"frictionless box, {pos.shape[0]} spheres", f"total energy, max relative drift over {nsteps} steps",
                   0.0, dev, dev, 1e-3, dev <= 1e-3, "energy conservation (e = 1, μ = 0)")]


# -- settled pile, spring-dashpot rolling ------------------------------------------------------


def settled_pile(quick: bool) -> list:
    """A pile of 4-sphere clumps settled with the epsd rolling model stays at rest for 10 s."""
    r = 0.005
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) * (0.6 * r / math.sqrt(3))
    ms = 4.0 / 3.0 * math.pi * r ** 3 * SOFT.density
    i_s = 0.4 * ms * r * r + ms * (0.6 * r) ** 2 * 2.0 / 3.0
    tpl = ClumpTemplate(tet, np.full(4, r), 4 * ms, np.full(3, 4 * i_s))
    rng = np.random.default_rng(7)
    n = 60
    half = 0.03
    pos = np.column_stack([rng.uniform(-half + 2 * r, half - 2 * r, n), rng.uniform(-half + 2 * r, half - 2 * r, n),
                           0.01 + np.arange(n) * 3.2 * r / 4])
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1)[:, None]
    walls = [Plane((0.0, 0.0, 0.0), (0, 0, 1), 1), Plane((-half, 0.0, 0.0), (1, 0, 0), 1),
             Plane((half, 0.0, 0.0), (-1, 0, 0), 1), Plane((0.0, -half, 0.0), (0, 1, 0), 1),
             Plane((0.0, half, 0.0), (0, -1, 0), 1)]
    mats = _table(0.4, 0.5, 0.3)
    sim = Simulation(assemble([tpl], np.zeros(n, dtype=int), pos, quaternions=quat), mats, walls,
                     EngineSettings(rolling_model="epsd", time_step_fraction=0.1, max_impact_speed=2.5))
    sim.run_for(3.0)
    com0 = sim.a["cpos"].mean(axis=0)
    ke0 = sim.energy()["kinetic_translational"] / n
    sim.run_for(10.0)
    creep = float(np.linalg.norm(sim.a["cpos"].mean(axis=0) - com0))
    ke1 = sim.energy()["kinetic_translational"] / n
    bound_creep = 1e-4
    bound_ke = 1e-9
    return [
        _check(f"settled pile, {n} clumps, epsd", "centre-of-mass creep over 10 s, m", f"< {bound_creep:g}", creep,
               None, bound_creep, creep < bound_creep, "rest: Ai et al. (2011) rolling spring-dashpot"),
        _check(f"settled pile, {n} clumps, epsd", "translational KE per clump at 13 s, J", f"< {bound_ke:g}", ke1,
               None, bound_ke, ke1 < bound_ke and ke1 <= max(ke0, bound_ke), "rest judged by translational energy"),
    ]
