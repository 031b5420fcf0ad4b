"""Engine extensions against analytic values and NumPy references: fixed sphere walls (SphereSet), linear
cohesion, impact-speed-dependent restitution and anisotropic sliding friction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gingercal.dem.contact_params import MaterialTable, PairSpec, SolidSpec
from gingercal.dem.kernels import contact_law
from gingercal.dem.output import read_vtk_points, write_walls_vtk
from gingercal.dem.settings import EngineSettings, load_settings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import ClumpTemplate, assemble, spheres
from gingercal.dem.walls import Motion, Plane, SphereSet, compile_walls, wall_triangles
from gingercal.errors import FileFormatError, InputError

SOFT = SolidSpec("soft", 1000.0, 1.0e7, 0.3)
STEEL = SolidSpec("steel", 7850.0, 2.0e11, 0.3)
G = 9.81


def table(e=0.5, mu=0.4, mur=0.0, kc=0.0):
    return MaterialTable((SOFT, STEEL), {(0, 0): PairSpec(e, mu, mur, kc), (0, 1): PairSpec(e, mu, mur, kc)})


def e_star(a, b):
    return 1.0 / ((1 - a.poisson_ratio ** 2) / a.youngs_modulus + (1 - b.poisson_ratio ** 2) / b.youngs_modulus)


def g_star(a, b):
    return 1.0 / ((2 - a.poisson_ratio) / a.G + (2 - b.poisson_ratio) / b.G)


def np_factor(a, n, t, kappa):
    """NumPy reference of the anisotropy factor f = κ^{-1/2} cos²θ + κ^{1/2} sin²θ (1 if a ∥ n or t = 0)."""
    at = a - (a @ n) * n
    if at @ at < 1e-18 or not np.any(t):
        return 1.0
    c2 = (at @ t) ** 2 / ((at @ at) * (t @ t))
    return c2 / math.sqrt(kappa) + math.sqrt(kappa) * (1 - c2)


def np_hertz_mindlin(delta, n, v, Rs, ms, Es, Gs, e, mu, dt, xi0, kc=0.0, kappa=1.0, ai=None, aj=None):
    """NumPy reference of one contact-law evaluation (docs/contact-law.md): force on body i, new ξ.

    With cohesion k_c the normal force is F_n^e + F_n^d − k_c π R* δ and the Coulomb cap uses the
    repulsive part; with κ != 1 the cap uses μ f (f_i at a wall, aj None; sqrt(f_i f_j) for two clumps).
    """
    beta = math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi ** 2) if e < 1 else 0.0
    vn = v @ n
    Sn = 2 * Es * math.sqrt(Rs * delta)
    Fn = 4 / 3 * Es * math.sqrt(Rs) * delta ** 1.5 - 2 * math.sqrt(5 / 6) * beta * math.sqrt(Sn * ms) * vn
    vt = v - vn * n
    xi = np.array(xi0, dtype=float)
    if np.any(xi):
        xi = xi - (xi @ n) * n
        xi *= np.linalg.norm(xi0) / np.linalg.norm(xi)
    xi = xi + vt * dt
    if kappa != 1.0:
        t = xi if np.any(xi) else vt
        f = np_factor(ai, n, t, kappa)
        if aj is not None:
            f = math.sqrt(f * np_factor(aj, n, t, kappa))
        mu = mu * f
    St = 8 * Gs * math.sqrt(Rs * delta)
    eta = -2 * math.sqrt(5 / 6) * beta * math.sqrt(St * ms)
    Ft = -St * xi - eta * vt
    if St * np.linalg.norm(xi) > mu * abs(Fn):
        xi *= mu * abs(Fn) / (St * np.linalg.norm(xi))
        Ft = -St * xi
    Fn -= kc * math.pi * Rs * delta
    return -Fn * n + Ft, xi


# -- step 1: fixed sphere walls -------------------------------------------------------------------


def test_sphere_set_validates_its_input():
    with pytest.raises(InputError, match="radius per centre"):
        compile_walls([SphereSet(np.zeros((2, 3)), np.ones(3))])
    with pytest.raises(InputError, match="> 0"):
        compile_walls([SphereSet(np.zeros((1, 3)), np.array([0.0]))])
    with pytest.raises(InputError, match="k >= 1"):
        compile_walls([SphereSet(np.zeros((0, 3)), np.zeros(0))])


def test_resting_on_a_fixed_sphere_gives_the_hertz_overlap_with_the_reduced_radius():
    # analytic: 4/3 E* sqrt(R*) δ^{3/2} = m g with R* = r R_w / (r + R_w); tolerance 1 %
    r, Rw = 0.004, 0.010
    st = spheres([[0.0, 0.0, Rw + r]], r, SOFT.density)
    sim = Simulation(st, table(e=0.2), [SphereSet([[0.0, 0.0, 0.0]], [Rw])], EngineSettings())
    sim.run_for(0.08)
    m = float(st.mass[0])
    Rs = r * Rw / (r + Rw)
    expect = (3 * m * G / (4 * e_star(SOFT, STEEL) * math.sqrt(Rs))) ** (2 / 3)
    delta = Rw + r - float(np.linalg.norm(sim.a["sx"][0]))
    assert abs(sim.a["cvel"][0, 2]) < 1e-6
    assert delta == pytest.approx(expect, rel=0.01)
    # R* = r would give a 12 % smaller overlap: the test tells the two apart
    assert abs(delta / ((3 * m * G / (4 * e_star(SOFT, STEEL) * math.sqrt(r))) ** (2 / 3)) - 1) > 0.1


@pytest.mark.parametrize("e", [0.3, 0.7])
def test_head_on_impact_on_a_fixed_sphere_rebounds_with_the_input_restitution(e):
    # analytic: the no-clip Tsuji damping gives v_out / v_in = e for any R*, m*; tolerance 1 %
    r, Rw, v = 0.004, 0.006, 0.5
    st = spheres([[0.0, 0.0, Rw + r + 1e-4]], r, SOFT.density, velocities=np.array([[0.0, 0.0, -v]]))
    sim = Simulation(st, table(e=e, mu=0.3), [SphereSet([[0.0, 0.0, 0.0]], [Rw])],
                     EngineSettings(gravity=(0.0, 0.0, 0.0), time_step_fraction=0.1))
    sim.run_for(0.01)
    assert float(np.linalg.norm(sim.a["sx"][0])) > Rw + r  # separated
    assert sim.a["cvel"][0, 2] / v == pytest.approx(e, rel=0.01)


def _two_sphere_clump():
    c = np.array([[0.003, 0.0, 0.0], [-0.003, 0.0, 0.0]])
    return ClumpTemplate(c, np.array([0.004, 0.003]), 4.0e-4, np.array([1.5e-9, 4.0e-9, 4.5e-9]))


def _clump_state(with_big_sphere: bool):
    tpl = [_two_sphere_clump()]
    q = np.array([[math.cos(0.2), 0.0, math.sin(0.2), 0.0]])
    pos = np.array([[0.0005, 0.001, 0.01055]])  # sphere 0 overlaps the wall sphere by 2e-5 m
    vel = np.array([[0.05, -0.02, -0.3]])
    om = np.array([[3.0, -8.0, 5.0]])
    if not with_big_sphere:
        return assemble(tpl, [0], pos, q, vel, om)
    # the same obstacle as a free sphere of (practically) infinite mass and inertia
    big = ClumpTemplate(np.zeros((1, 3)), np.array([0.006]), 1.0e20, np.full(3, 1.0e20))
    return assemble([tpl[0], big], [0, 1], np.vstack([pos, [[0.0, 0.0, 0.0]]]),
                    np.vstack([q, [[1.0, 0, 0, 0]]]), np.vstack([vel, [[0.0, 0, 0]]]),
                    np.vstack([om, [[0.0, 0, 0]]]))


def test_clump_on_a_sphere_set_matches_the_numpy_reference_and_the_infinite_mass_pair():
    mats = MaterialTable((SOFT, SOFT), {(0, 0): PairSpec(0.4, 0.3, 0.0), (0, 1): PairSpec(0.4, 0.3, 0.0)})
    s = EngineSettings(gravity=(0.0, 0.0, 0.0), rolling_model="cdt_liggghts")
    wall = SphereSet([[0.0, 0.0, 0.0]], [0.006], material=1)
    sim = Simulation(_clump_state(False), mats, [wall], s)
    # the initial forces (evaluated once at set-up with dt = 0) against the NumPy reference
    a = sim.a
    touching = 0
    for k in range(2):
        x = a["sx"][k]
        r = a["sr"][k]
        d = np.linalg.norm(x)
        delta = 0.006 + r - d
        if delta <= 0:
            assert np.all(a["sf"][k] == 0)
            continue
        touching += 1
        n = -x / d  # from the particle sphere toward the wall sphere
        c = x + (r - 0.5 * delta) * n
        w = sim.omega_world()[0]
        v = a["cvel"][0] + np.cross(w, c - a["cpos"][0])
        Rs = r * 0.006 / (r + 0.006)
        f, _ = np_hertz_mindlin(delta, n, v, Rs, a["cmass"][0], e_star(SOFT, SOFT), g_star(SOFT, SOFT), 0.4, 0.3, 0.0,
                                np.zeros(3))
        assert np.allclose(a["sf"][k], f, rtol=1e-12, atol=1e-15 * np.linalg.norm(f))
    assert touching == 1
    # the same clump against a free sphere of infinite mass: the same motion (m* = m m2/(m + m2) -> m)
    free = Simulation(_clump_state(True), MaterialTable((SOFT,), {(0, 0): PairSpec(0.4, 0.3, 0.0)}), [], s)
    sim.run(1500)
    free.run(1500)
    assert sim.a["cvel"][0, 2] > 0  # bounced
    assert np.allclose(sim.a["cpos"][0], free.a["cpos"][0], rtol=0, atol=1e-12)
    assert np.allclose(sim.a["cvel"][0], free.a["cvel"][0], rtol=0, atol=1e-9)
    assert np.allclose(sim.a["cL"][0], free.a["cL"][0], rtol=1e-9, atol=1e-18)


def test_sphere_wall_candidates_from_the_grid_equal_brute_force():
    # a bed of 1200 wall spheres on a moving, rotating body; candidates at the last rebuild vs all pairs
    rng = np.random.default_rng(4)
    cen = np.column_stack([rng.uniform(-0.1, 0.1, 1200), rng.uniform(-0.1, 0.1, 1200), rng.uniform(-0.01, 0.0, 1200)])
    rad = rng.uniform(0.002, 0.007, 1200)
    bed = SphereSet(cen, rad, motion=Motion(velocity=(0.01, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.5)))
    pos = np.column_stack([rng.uniform(-0.1, 0.1, 300), rng.uniform(-0.1, 0.1, 300), rng.uniform(0.003, 0.012, 300)])
    st = spheres(pos, rng.uniform(0.002, 0.004, 300), SOFT.density)
    sim = Simulation(st, table(), [bed], EngineSettings(skin=0.002))
    sim.run(400)
    a = sim.a
    assert sim.rebuilds > 1
    R = a["build_rot"][0]
    world = (cen - a["body_pivot0"][0]) @ R.T + a["build_pivot"][0]
    d = np.linalg.norm(a["sx_build"][:, None, :] - world[None, :, :], axis=2) - rad[None, :]
    expect = d < a["sr"][:, None] + sim.skin
    total = 0
    for s in range(300):
        got = a["wall_k"][a["wall_start"][s]:a["wall_start"][s + 1]]
        assert list(got) == list(np.flatnonzero(expect[s])), s
        total += got.size
    assert total > 40


def test_sphere_walls_are_drawn_for_vtk(tmp_path):
    w = compile_walls([SphereSet([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]], [0.005, 0.003],
                                 motion=Motion(velocity=(0.0, 0.0, 1.0)))])
    a = dict(w)
    a["body_pivot"] = a["body_pivot"] + [0.0, 0.0, 0.1]  # the body moved up 0.1 m
    tris = wall_triangles(a)
    assert tris.shape == (160, 3, 3)
    r0 = np.linalg.norm(tris[:80] - [0.0, 0.0, 0.1], axis=2)
    r1 = np.linalg.norm(tris[80:] - [0.02, 0.0, 0.1], axis=2)
    assert np.allclose(r0, 0.005, rtol=1e-12) and np.allclose(r1, 0.003, rtol=1e-12)
    st = spheres([[0.0, 0.0, 0.05]], 0.004, SOFT.density)
    sim = Simulation(st, table(), [SphereSet([[0.0, 0.0, 0.0]], [0.005])], EngineSettings())
    pts = read_vtk_points(write_walls_vtk(tmp_path / "walls.vtk", sim))
    assert pts.shape == (240, 3) and np.allclose(np.linalg.norm(pts, axis=1), 0.005)


# -- the extended contact law against its NumPy reference ----------------------------------------


def _unit(v):
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("seed", range(3))
def test_extended_contact_law_matches_the_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    for _ in range(60):
        delta = rng.uniform(1e-6, 1e-4)
        n = _unit(rng.normal(size=3))
        v = rng.normal(size=3) * 0.5
        Rs, ms = rng.uniform(1e-3, 1e-2), rng.uniform(1e-3, 1e-1)
        Es, Gs = rng.uniform(1e6, 1e9), rng.uniform(1e6, 1e9)
        e, mu, dt = rng.uniform(0.1, 1.0), rng.uniform(0, 1), 1e-6
        xi0 = rng.normal(size=3) * 1e-6 if rng.uniform() < 0.8 else np.zeros(3)
        kc = rng.choice([0.0, rng.uniform(1e3, 1e7)])
        kappa = rng.choice([1.0, rng.uniform(0.2, 5.0)])
        ai, aj = _unit(rng.normal(size=3)), _unit(rng.normal(size=3))
        two = bool(rng.integers(2))
        beta = contact_law.effective_beta(e, 1.0, 0.0, 1.0) if e < 0.99 else math.log(e) / math.sqrt(
            math.log(e) ** 2 + math.pi ** 2)
        out = contact_law.hertz_mindlin_ext(delta, *n, *v, Rs, ms, Es, Gs, beta, mu, False, dt, *xi0, kc, kappa,
                                            *ai, *aj, two)
        f, xi = np_hertz_mindlin(delta, n, v, Rs, ms, Es, Gs, e, mu, dt, xi0, kc, kappa, ai, aj if two else None)
        assert np.allclose(out[:3], f, rtol=1e-9, atol=1e-12 * np.linalg.norm(f))
        assert np.allclose(out[6:], xi, rtol=1e-9, atol=1e-20)
        # the elastic normal force (rolling models) does not see the cohesion
        assert out[3] == pytest.approx(4 / 3 * Es * math.sqrt(Rs) * delta ** 1.5, rel=1e-12)


def test_defaults_of_the_extended_law_are_the_plain_law_bit_for_bit():
    rng = np.random.default_rng(7)
    for _ in range(50):
        args = (rng.uniform(1e-6, 1e-4), *_unit(rng.normal(size=3)), *rng.normal(size=3), 0.004, 0.01, 1e7, 4e6,
                -0.2, 0.5, bool(rng.integers(2)), 1e-5, *(rng.normal(size=3) * 1e-6))
        plain = contact_law.hertz_mindlin(*args)
        ext = contact_law.hertz_mindlin_ext(*args, 0.0, 1.0, *_unit(rng.normal(size=3)), 0.0, 0.0, 0.0, True)
        assert plain == ext


def test_friction_factor_limits():
    n = (0.0, 0.0, 1.0)
    k = 4.0
    assert contact_law.friction_factor(1.0, 0, 0, *n, 1.0, 0, 0, k) == pytest.approx(0.5)   # along: κ^{-1/2}
    assert contact_law.friction_factor(1.0, 0, 0, *n, 0, 3.0, 0, k) == pytest.approx(2.0)   # across: κ^{1/2}
    assert contact_law.friction_factor(0, 0, 1.0, *n, 1.0, 0, 0, k) == 1.0                  # axis along n
    assert contact_law.friction_factor(1.0, 0, 0, *n, 0, 0, 0, k) == 1.0                    # no direction
    # 45°: the arithmetic mean of the two factors
    assert contact_law.friction_factor(1.0, 0, 0, *n, 1.0, 1.0, 0, k) == pytest.approx(1.25)


# -- step 2: cohesion ----------------------------------------------------------------------------


def _cohesive_overlap(m, r, Es, kc):
    # solve 4/3 E* sqrt(R) δ^{3/2} − k_c π R δ = m g on its increasing branch (bisection)
    f = lambda d: 4 / 3 * Es * math.sqrt(r) * d ** 1.5 - kc * math.pi * r * d - m * G  # noqa: E731
    lo = (kc * math.pi * r / (2 * Es * math.sqrt(r))) ** 2
    hi = 1e-3
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("kc", [0.0, 1.0e5, 4.0e5])
def test_cohesive_sphere_rests_at_the_cohesive_hertz_overlap(kc):
    # analytic: F_n^e(δ) − k_c π R δ = m g at rest on a plane (R* = R); tolerance 1 %
    r = 0.004
    st = spheres([[0.0, 0.0, r]], r, SOFT.density)
    sim = Simulation(st, table(e=0.2, kc=kc), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))], EngineSettings())
    sim.run_for(0.08)
    m = float(st.mass[0])
    expect = _cohesive_overlap(m, r, e_star(SOFT, STEEL), kc)
    delta = r - float(sim.a["sx"][0, 2])
    assert abs(sim.a["cvel"][0, 2]) < 1e-6
    assert delta == pytest.approx(expect, rel=0.01)
    if kc >= 4e5:
        assert delta > 2.0 * _cohesive_overlap(m, r, e_star(SOFT, STEEL), 0.0)  # cohesion matters here


def _slow_drop(kc, steps=4000):
    r = 0.004
    st = spheres([[0.0, 0.0, r + 2e-5]], r, SOFT.density, velocities=np.array([[0.0, 0.0, -0.05]]))
    sim = Simulation(st, table(e=0.5, kc=kc), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))],
                     EngineSettings(time_step_fraction=0.1))
    # highest point of the sphere's gap to the plane after its first touch (< 0: it never left)
    top = -math.inf
    touched = False
    for _ in range(steps // 25):
        sim.run(25)
        gap = float(sim.a["sx"][0, 2]) - r
        touched = touched or gap < 0
        if touched:
            top = max(top, gap)
    return sim, top


def test_a_slow_drop_sticks_with_strong_cohesion_and_rebounds_without():
    sticky, top_sticky = _slow_drop(1.0e6)
    dry, top_dry = _slow_drop(0.0)
    # without cohesion: the sphere leaves the plane (rebound height ~ (e v)^2 / 2g = 3e-5 m)
    assert top_dry > 1e-5
    # with k_c = 1e6 Pa it never separates and comes to rest in contact
    assert top_sticky < 0.0 and abs(sticky.a["cvel"][0, 2]) < 1e-5
    # k_c = 0 is the dry contact bit for bit
    plain = Simulation(spheres([[0.0, 0.0, 0.00402]], 0.004, SOFT.density, velocities=np.array([[0.0, 0.0, -0.05]])),
                       MaterialTable((SOFT, STEEL), {(0, 0): PairSpec(0.5, 0.4, 0.0), (0, 1): PairSpec(0.5, 0.4, 0.0)}),
                       [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))], EngineSettings(time_step_fraction=0.1))
    plain.run(4000)
    assert np.array_equal(plain.a["cpos"], dry.a["cpos"]) and np.array_equal(plain.a["cvel"], dry.a["cvel"])


def test_energy_balance_closes_with_cohesion():
    # the oblique frictional bounce of tests/test_dem_engine.py, now with a cohesion that captures the sphere
    # and pulls it to δ = 1.8e-4 m (no rolling friction: cdt's constant torque, scaled by F_n^e ~ 900 m g
    # here, chatters at rest and its bookkeeping does not close; see docs/contact-law.md)
    st = spheres([[0.0, 0.0, 0.0045]], 0.004, SOFT.density, velocities=np.array([[0.05, 0.0, -0.05]]))
    sim = Simulation(st, table(0.5, 0.3, 0.0, kc=1.0e6), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))],
                     EngineSettings(time_step_fraction=0.05))
    e0 = sim.energy()
    sim.run(20000)
    e = sim.energy()
    assert e["cohesion"] < 0 and e["dissipated_damping"] > 0
    # without the cohesion term the books would be off by |cohesion|; with it they close to the
    # integration error: 2 % of the energy that changed form (as the dry test's tolerance)
    moved = (e0["kinetic_translational"] - e["kinetic_translational"]) + abs(e["cohesion"])
    assert abs(e["total"] - e0["total"]) < 0.02 * moved
    assert abs(e["cohesion"]) > 0.1 * moved


def test_cohesion_is_read_from_materials_and_checked(tmp_path):
    from gingercal.io.materials import default_materials, read_materials, write_materials

    path = tmp_path / "materials.toml"
    write_materials(path, default_materials())
    assert all(p.cohesion == 0.0 for p in MaterialTable.from_materials(read_materials(path)).pairs.values())
    text = path.read_text()
    block = ('\n[contacts.particle-particle.cohesion]\nvalue = 2.5e4\ncommand = "hand"\nsource = "test"\n'
             'created = "2026-12-17T00:00:00Z"\ngingercal_version = "0.1.0"\n')
    path.write_text(text + block)
    mats = MaterialTable.from_materials(read_materials(path))
    assert mats.pairs[(0, 0)].cohesion == 2.5e4 and mats.arrays()["cohesion"][0, 0] == 2.5e4
    # written back unchanged
    write_materials(tmp_path / "again.toml", read_materials(path))
    assert read_materials(tmp_path / "again.toml").contacts["particle-particle"].cohesion.value == 2.5e4
    path.write_text(text + block.replace("2.5e4", "-1.0"))
    with pytest.raises(FileFormatError, match="cohesion"):
        read_materials(path)
    with pytest.raises(InputError, match="cohesion"):
        MaterialTable((SOFT,), {(0, 0): PairSpec(0.5, 0.5, 0.1, float("nan"))})


# -- step 3: impact-speed-dependent restitution --------------------------------------------------


def e_eff(e, v0, alpha, vref=1.0):
    return min(max(e * (max(v0, 1e-3) / vref) ** (-alpha), 0.01), 0.99)


@pytest.mark.parametrize("height", [0.02, 0.1, 0.5])
def test_drop_rebound_follows_the_speed_dependent_restitution(height):
    # impact speed sqrt(2 g h) of a drop from h (gravity off during the impact so that v_out / v_in is
    # the contact's e); analytic e_eff = e (v0 / v_ref)^(-α), α = 0.2; tolerance 1 %. A skin of 1e-7 m and
    # a second sphere flying past far above (the lists are rebuilt when spheres move relative to each other)
    # rebuild the lists at almost every step of the contact: the recorded v0 must survive them.
    r, e, alpha = 0.004, 0.6, 0.2
    v = math.sqrt(2 * G * height)
    st = spheres([[0.0, 0.0, r + 1e-5], [-0.05, 0.0, 0.05]], r, SOFT.density,
                 velocities=np.array([[0.0, 0.0, -v], [1.0, 0.0, 0.0]]))
    s = EngineSettings(gravity=(0.0, 0.0, 0.0), time_step_fraction=0.05, restitution_speed_exponent=alpha,
                       restitution_reference_speed=1.0, skin=1e-7)
    sim = Simulation(st, table(e=e), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))], s)
    sim.run_for(0.006)
    assert sim.a["sx"][0, 2] > r and sim.rebuilds > 20
    assert sim.a["cvel"][0, 2] / v == pytest.approx(e_eff(e, v, alpha), rel=0.01)
    assert abs(e_eff(e, v, alpha) / e - 1) > 0.05  # differs from the constant e


def test_pair_impact_uses_the_relative_approach_speed():
    r, e, alpha, vref = 0.004, 0.7, 0.3, 0.5
    st = spheres([[0.0, 0.0, 0.0], [2 * r + 1e-5, 0.0, 0.0]], r, SOFT.density,
                 velocities=np.array([[0.6, 0.0, 0.0], [-0.6, 0.0, 0.0]]))
    s = EngineSettings(gravity=(0.0, 0.0, 0.0), time_step_fraction=0.05, restitution_speed_exponent=alpha,
                       restitution_reference_speed=vref)
    sim = Simulation(st, table(e=e), [], s)
    sim.run_for(0.004)
    assert sim.a["cvel"][1, 0] - sim.a["cvel"][0, 0] == pytest.approx(1.2 * e_eff(e, 1.2, alpha, vref), rel=0.01)


def test_new_engine_settings_load_and_are_range_checked(tmp_path):
    p = tmp_path / "engine.toml"
    p.write_text("restitution_speed_exponent = 0.2\nrestitution_reference_speed = 2\nfriction_anisotropy = 1.5\n")
    s = load_settings(p)
    assert (s.restitution_speed_exponent, s.restitution_reference_speed, s.friction_anisotropy) == (0.2, 2.0, 1.5)
    for bad in ("restitution_speed_exponent = -0.1", "restitution_reference_speed = 0", "friction_anisotropy = 0",
                "friction_anisotropy = nan"):
        p.write_text(bad + "\n")
        with pytest.raises(FileFormatError, match=bad.split(" ")[0]):
            load_settings(p)
    # records of plain-law runs are unchanged (run keys hash them); non-default values are recorded and reload
    assert not {"restitution_speed_exponent", "restitution_reference_speed", "friction_anisotropy"} & set(
        EngineSettings().to_dict())
    s = EngineSettings(restitution_speed_exponent=0.1, friction_anisotropy=0.5)
    assert load_settings_roundtrip(tmp_path, s) == s


def load_settings_roundtrip(tmp_path, s):
    import tomli_w

    p = tmp_path / "again.toml"
    p.write_text(tomli_w.dumps(s.to_dict()))
    return load_settings(p)


# -- step 4: anisotropic friction ----------------------------------------------------------------


def _box_clump(r=0.002):
    # a 4 x 2 x 1 grid of touching spheres: 16 x 8 x 4 mm, long axis = body x (smallest moment)
    xs = np.array([-3, -1, 1, 3]) * r
    ys = np.array([-1, 1]) * r
    c = np.array([[x, y, 0.0] for x in xs for y in ys])
    ms = 4 / 3 * math.pi * r ** 3 * SOFT.density
    inertia = np.array([np.sum(0.4 * ms * r ** 2 + ms * (c[:, 1] ** 2 + c[:, 2] ** 2)),
                        np.sum(0.4 * ms * r ** 2 + ms * (c[:, 0] ** 2 + c[:, 2] ** 2)),
                        np.sum(0.4 * ms * r ** 2 + ms * (c[:, 0] ** 2 + c[:, 1] ** 2))])
    return ClumpTemplate(c, np.full(8, r), 8 * ms, inertia)


def _tilted_box_speed(theta_deg, across, mu, kappa, yaw=0.0, duration=0.3):
    # a horizontal plane with gravity tilted by θ (the tilted plate), sliding along body x (or across: y)
    r = 0.002
    th = math.radians(theta_deg)
    g = (0.0, G * math.sin(th), -G * math.cos(th)) if across else (G * math.sin(th), 0.0, -G * math.cos(th))
    q = [[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]]
    st = assemble([_box_clump(r)], [0], [[0.0, 0.0, r]], q)
    sim = Simulation(st, table(e=0.3, mu=mu), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))],
                     EngineSettings(gravity=g, friction_anisotropy=kappa))
    sim.run_for(duration)
    return float(np.linalg.norm(sim.a["cvel"][0, :2]))


@pytest.mark.parametrize("across", [False, True])
def test_box_slides_at_the_anisotropic_friction_angle(across):
    # analytic: sliding starts at θ = atan(μ f), f = κ^{-1/2} along the long axis, κ^{1/2} across;
    # μ = 0.4, κ = 2: 15.8° along, 29.5° across; bracketed within ±0.4° (tolerance 0.5°)
    mu, kappa = 0.4, 2.0
    f = kappa ** (0.5 if across else -0.5)
    theta_c = math.degrees(math.atan(mu * f))
    below = _tilted_box_speed(theta_c - 0.4, across, mu, kappa)
    above = _tilted_box_speed(theta_c + 0.4, across, mu, kappa)
    assert below < 1e-4, below
    # sliding: accelerating at g (sin θ − μ f cos θ), about 0.07 m/s² here, so > 0.01 m/s after 0.3 s
    assert above > 0.01, above


def test_isotropic_friction_is_bit_identical_and_rotated_box_uses_the_angle():
    # κ = 1 takes the plain code path: identical arrays to the default settings
    r = 0.002
    st = assemble([_box_clump(r)], [0], [[0.0, 0.0, r]], [[math.cos(0.3), 0.0, 0.0, math.sin(0.3)]],
                  [[0.2, 0.05, -0.1]])
    a = Simulation(st, table(), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))], EngineSettings())
    b = Simulation(st, table(), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))], EngineSettings(friction_anisotropy=1.0))
    a.run(3000)
    b.run(3000)
    for k in ("cpos", "cvel", "cL", "wht", "esph"):
        assert np.array_equal(a.a[k], b.a[k]), k
    # long axis at 90° to the slope (yawed box sliding "along" world x) behaves as "across"
    mu, kappa = 0.4, 2.0
    theta_across = math.degrees(math.atan(mu * math.sqrt(kappa)))
    assert _tilted_box_speed(theta_across - 0.4, False, mu, kappa, yaw=math.pi / 2) < 1e-4


# -- all extensions together: determinism and restart --------------------------------------------


def _busy_system():
    rng = np.random.default_rng(12)
    n = 40
    g = np.arange(4) * 0.011
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)[:n] + rng.uniform(-1e-3, 1e-3, (n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    vel = -(pos - pos.mean(0)) * 20.0
    st = assemble([_two_sphere_clump(), ClumpTemplate.sphere(0.004, SOFT.density)], rng.integers(0, 2, n), pos, q,
                  vel, rng.normal(0, 5.0, (n, 3)))
    walls = [Plane((0.0, 0.0, -0.0048), (0.0, 0.0, 1.0)),
             SphereSet(rng.uniform(0.0, 0.035, (30, 3)) * [1, 1, 0] + [0, 0, -0.009], np.full(30, 0.005))]  # top -0.004
    s = EngineSettings(rolling_model="epsd", restitution_speed_exponent=0.2, restitution_reference_speed=0.5,
                       friction_anisotropy=1.8)
    return st, table(0.5, 0.4, 0.1, kc=2.0e4), walls, s


def test_extensions_restart_bit_identically(tmp_path):
    st, mats, walls, s = _busy_system()
    sim = Simulation(st, mats, walls, s)
    seen = {"pair": False, "wall": False}

    def look(sm):
        seen["pair"] |= bool(np.any(sm.a["ht"][:, 3] > 0))
        seen["wall"] |= bool(np.any(sm.a["wht"][:, 3] > 0))

    sim.run(1200, callback=look, chunk=20)
    assert sim.a["ht"].shape[1] == 4 and seen["pair"] and seen["wall"]  # approach speeds were recorded
    path = sim.save_checkpoint(tmp_path / "ck.npz")
    sim.run(600)
    again = Simulation.load_checkpoint(path)
    again.run(600)
    for k in sim.a:
        assert np.array_equal(sim.a[k], again.a[k]), k


@pytest.mark.slow
def test_extensions_serial_equals_parallel():
    st, mats, walls, s = _busy_system()
    ser = Simulation(st, mats, walls, s)
    par = Simulation(st, mats, walls, EngineSettings(**{**s.to_dict(), "gravity": tuple(s.gravity), "parallel": True}))
    ser.run(1000)
    par.run(1000)
    assert np.any(ser.a["wht"][:, 3] > 0)
    for k in ("cpos", "cquat", "cvel", "cL", "ht", "wht", "esph"):
        assert np.array_equal(ser.a[k], par.a[k]), k
