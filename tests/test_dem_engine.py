"""Physical invariants and engineering guarantees of the DEM engine: momentum, determinism, restart, walls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gingercal.dem.contact_params import MaterialTable, PairSpec, SolidSpec
import gingercal.dem.simulation as simulation_module
from gingercal.dem.output import Trajectory, load_trajectory
from gingercal.dem.settings import SORT_MIN_SPHERES, EngineSettings, load_settings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import ClumpTemplate, assemble, spheres
from gingercal.dem.walls import BoundedPlane, Cylinder, Motion, Plane, TriangleMesh
from gingercal.errors import FileFormatError, InputError, SimulationError

SOFT = SolidSpec("soft", 1000.0, 1.0e7, 0.3)
STEEL = SolidSpec("steel", 7850.0, 2.0e11, 0.3)


def table(e=0.5, mu=0.4, mur=0.1):
    return MaterialTable((SOFT, STEEL), {(0, 0): PairSpec(e, mu, mur), (0, 1): PairSpec(e, mu, mur)})


def random_clumps(seed, n=40, with_velocity=True):
    rng = np.random.default_rng(seed)
    tpl = [ClumpTemplate.sphere(0.004, SOFT.density),
           ClumpTemplate(np.array([[0.003, 0, 0], [-0.003, 0, 0], [0, 0.002, 0]]), np.array([0.004, 0.003, 0.003]),
                         6e-4, np.array([2e-9, 4e-9, 5e-9]))]
    side = int(math.ceil(n ** (1 / 3)))
    g = np.arange(side) * 0.011
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)[:n]
    pos += rng.uniform(-0.001, 0.001, pos.shape)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    centre = pos.mean(0)
    vel = -(pos - centre) * 20.0 + rng.normal(0, 0.05, pos.shape) if with_velocity else None
    return assemble(tpl, rng.integers(0, 2, n), pos, q, vel, rng.normal(0, 5.0, (n, 3)))


def run(state, settings, steps, walls=(), mats=None):
    sim = Simulation(state, mats or table(), list(walls), settings)
    sim.run(steps)
    return sim


@pytest.mark.parametrize("model", ["cdt", "cdt_liggghts", "epsd"])
def test_only_the_commercial_rolling_model_resists_a_spin_about_the_contact_normal(model):
    # a sphere resting on a floor and spinning about the vertical: the tangential force has no moment about
    # the normal, so only a rolling model's own torque can slow the spin.  cdt (-mu_r F_n R w_hat on the
    # body) does, at the rate mu_r m g R / (2/5 m R^2); LIGGGHTS' cdt removes the normal (twisting) part of
    # its torque (rolling_model_cdt.h) and epsd uses the rolling part of the relative rotation only
    r, w0, mur, g = 0.005, 20.0, 0.2, 9.81
    # placed at its resting Hertz overlap, m g = 4/3 E* sqrt(r) delta^(3/2), so F_n^e = m g from the start
    es = 1.0 / ((1 - SOFT.poisson_ratio ** 2) / SOFT.youngs_modulus
                + (1 - STEEL.poisson_ratio ** 2) / STEEL.youngs_modulus)
    m = 4.0 / 3.0 * math.pi * r ** 3 * SOFT.density
    delta = (m * g / (4.0 / 3.0 * es * math.sqrt(r))) ** (2.0 / 3.0)
    st = spheres([[0.0, 0.0, r - delta]], r, SOFT.density, omega=np.array([[0.0, 0.0, w0]]))
    sim = Simulation(st, table(mur=mur), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))],
                     EngineSettings(gravity=(0.0, 0.0, -g), rolling_model=model))
    sim.run(int(round(0.01 / sim.dt)))  # cdt takes ~0.02 s to stop the spin
    assert sim.contact_count() == 0 and int(sim.a["wall_start"][-1]) == 1  # resting on the floor only
    w = sim.omega_world()[0]
    if model == "cdt":
        # lever arm r - delta/2 (contact point to centre)
        expect = w0 - mur * m * g * (r - delta / 2) / (0.4 * m * r * r) * sim.time
        assert w[2] == pytest.approx(expect, rel=1e-3)
    else:
        assert w[2] == pytest.approx(w0, rel=1e-12)
    assert abs(w[0]) + abs(w[1]) < 1e-9 * w0


@pytest.mark.parametrize("model,mur", [("cdt", 0.0), ("cdt_liggghts", 0.2), ("epsd", 0.2)])
def test_momentum_is_conserved_in_a_colliding_cluster(model, mur):
    # cdt with rolling friction applies each body's own torque (not action-reaction): it does not conserve L
    state = random_clumps(1)
    sim = Simulation(state, table(mur=mur), [], EngineSettings(gravity=(0.0, 0.0, 0.0), rolling_model=model))
    p0 = (sim.a["cmass"][:, None] * sim.a["cvel"]).sum(0)
    L0 = sim.angular_momentum()
    sim.run(3000)
    assert sim.contact_count() > 0 or sim.rebuilds > 1
    p1 = (sim.a["cmass"][:, None] * sim.a["cvel"]).sum(0)
    scale = float(np.sum(sim.a["cmass"] * np.linalg.norm(sim.a["cvel"], axis=1)))
    assert np.allclose(p1, p0, atol=1e-12 * scale)
    assert np.allclose(sim.angular_momentum(), L0, atol=1e-10 * np.linalg.norm(L0) + 1e-16)
    assert sim.energy()["dissipated_damping"] > 0


def test_repeat_runs_and_serial_parallel_are_bit_identical():
    state = random_clumps(2)
    a = run(state, EngineSettings(gravity=(0.0, 0.0, 0.0), parallel=False), 600)
    b = run(state, EngineSettings(gravity=(0.0, 0.0, 0.0), parallel=False), 600)
    c = run(state, EngineSettings(gravity=(0.0, 0.0, 0.0), parallel=True), 600)
    assert a.contact_count() > 0
    for k in ("cpos", "cquat", "cvel", "cL", "ht", "esph"):
        assert np.array_equal(a.a[k], b.a[k]), k
        assert np.array_equal(a.a[k], c.a[k]), k


def test_restart_continues_bit_identically(tmp_path):
    state = random_clumps(3)
    settings = EngineSettings(rolling_model="epsd")
    walls = [Plane((0.0, 0.0, -0.01), (0.0, 0.0, 1.0))]
    sim = Simulation(state, table(), walls, settings)
    sim.run(700)
    path = sim.save_checkpoint(tmp_path / "ck.npz")
    sim.run(900)
    again = Simulation.load_checkpoint(path)
    assert again.step == 700
    again.run(900)
    for k in sim.a:
        assert np.array_equal(sim.a[k], again.a[k]), k
    assert again.time == sim.time


def test_results_do_not_depend_on_clump_order():
    state = random_clumps(4)
    perm = np.random.default_rng(0).permutation(state.n_clumps)
    inv = np.argsort(perm)
    kinds = np.array([0 if (state.clump_start[c + 1] - state.clump_start[c]) == 1 else 1 for c in range(state.n_clumps)])
    tpl = [ClumpTemplate.sphere(0.004, SOFT.density),
           ClumpTemplate(np.array([[0.003, 0, 0], [-0.003, 0, 0], [0, 0.002, 0]]), np.array([0.004, 0.003, 0.003]),
                         6e-4, np.array([2e-9, 4e-9, 5e-9]))]
    permuted = assemble(tpl, kinds[perm], state.pos[perm], state.quat[perm], state.vel[perm], state.omega_body[perm])
    s = EngineSettings(gravity=(0.0, 0.0, -9.81))
    # the summation order changes with the numbering, so agreement is to round-off, which collisions
    # amplify (chaos): 1e-18 m after 150 steps, 2e-15 m after 600 here
    a = run(state, s, 600)
    b = run(permuted, s, 600)
    assert a.contact_count() > 0
    assert np.allclose(a.a["cpos"], b.a["cpos"][inv], rtol=0, atol=1e-13)
    assert np.allclose(a.a["cvel"], b.a["cvel"][inv], rtol=0, atol=1e-10)


def test_state_take_reorders_clumps_with_their_spheres():
    state = random_clumps(6, n=30)
    perm = np.random.default_rng(2).permutation(state.n_clumps)
    t = state.take(perm)
    assert np.array_equal(t.pos, state.pos[perm])
    x, y = state.sphere_positions(), t.sphere_positions()
    for k, c in enumerate(perm):
        a, b = state.clump_start[c], state.clump_start[c + 1]
        assert np.array_equal(y[t.clump_start[k]:t.clump_start[k + 1]], x[a:b])
        assert np.array_equal(t.sphere_radius[t.clump_start[k]:t.clump_start[k + 1]], state.sphere_radius[a:b])
    assert np.array_equal(t.take(np.argsort(perm)).sphere_offset, state.sphere_offset)
    with pytest.raises(InputError, match="clump indices"):
        state.take([state.n_clumps])


def _index_spread(sim):
    rs = sim.a["row_start"]
    rows = np.repeat(np.arange(rs.shape[0] - 1), np.diff(rs))
    return float(np.median(np.abs(sim.a["pair_j"][: rs[-1]] - rows)))


def test_large_systems_step_in_spatial_order_and_report_in_input_order(tmp_path, monkeypatch):
    state = random_clumps(5, n=640)
    shuffled = state.take(np.random.default_rng(1).permutation(state.n_clumps))
    assert shuffled.n_spheres >= SORT_MIN_SPHERES
    s = EngineSettings(gravity=(0.0, 0.0, -9.81), parallel=False)
    sim = run(shuffled, s, 300)
    n = shuffled.n_clumps
    assert np.array_equal(np.sort(sim.order), np.arange(n)) and not np.array_equal(sim.order, np.arange(n))
    st = sim.state()
    traj = Trajectory()
    traj.record(sim)
    traj.save(tmp_path / "t.npz", sim)
    ck = sim.save_checkpoint(tmp_path / "ck.npz")
    monkeypatch.setattr(simulation_module, "SORT_MIN_SPHERES", 10 ** 9)
    ref = run(shuffled, s, 300)  # the same system stepped in the input order
    assert np.array_equal(ref.order, np.arange(n)) and ref.input_index() is None
    assert ref.contact_count() > 100
    # neighbours in space are near in index (the point of the order)
    assert _index_spread(sim) < 0.2 * _index_spread(ref)
    # the same physics, to round-off (summation order differs), reported in the input order
    assert np.allclose(st.pos, ref.a["cpos"], rtol=0, atol=1e-12)
    assert np.allclose(st.vel, ref.a["cvel"], rtol=0, atol=1e-9)
    assert np.allclose(st.sphere_positions(), ref.sphere_positions(), rtol=0, atol=1e-12)
    t = load_trajectory(tmp_path / "t.npz")
    assert np.allclose(t["position"][0], ref.a["cpos"], atol=1e-6)
    assert np.array_equal(t["clump_start"], shuffled.clump_start)
    assert np.array_equal(t["sphere_radius"], shuffled.sphere_radius)
    again = Simulation.load_checkpoint(ck)
    assert np.array_equal(again.order, sim.order)
    again.run(50)
    sim.run(50)
    assert np.array_equal(again.a["cpos"], sim.a["cpos"])


def _scrambled_order(x, cell):
    # a stand-in for the spatial order in _resort: a permutation that depends on the positions only
    # (so that a restart draws the same one), far from the identity (most pairs swap rows)
    return np.random.default_rng(int(np.abs(x).sum() * 1e6) % 2 ** 32).permutation(x.shape[0])


@pytest.mark.parametrize("model", ["epsd", "cdt_liggghts"])
def test_resort_renumbers_the_clumps_without_changing_the_physics(monkeypatch, model):
    # a renumbering between steps carries every per-clump and per-sphere quantity, the pair and wall
    # histories (sign-flipped where a pair's spheres swap roles) and the energy counters with it
    state = random_clumps(7, n=640, with_velocity=False)
    assert state.n_spheres >= SORT_MIN_SPHERES
    # strong gravity: within 150 steps the lowest layer lands on the plane (wall histories)
    s = EngineSettings(gravity=(0.0, 0.0, -200.0), rolling_model=model, parallel=False)
    walls = [Plane((0.0, 0.0, -0.007), (0.0, 0.0, 1.0))]
    mats = table(mur=0.2)
    a = run(state, s, 150, walls, mats)
    b = run(state, s, 150, walls, mats)
    assert a.contact_count() > 30 and int(a.a["wall_start"][-1]) > 30
    assert np.any(a.a["ht"] != 0.0) and (model != "epsd" or np.any(a.a["hr"] != 0.0))
    order0 = a.order.copy()
    monkeypatch.setattr(simulation_module, "spatial_order", _scrambled_order)
    a._resort()
    assert not np.array_equal(a.order, order0)
    assert np.array_equal(np.sort(a.order), np.arange(state.n_clumps))
    for sim in (a, b):
        sim.run(150)  # 150 < SORT_INTERVAL: no other re-sort
    sa, sb = a.state(), b.state()
    assert np.allclose(sa.pos, sb.pos, rtol=0, atol=1e-12)
    assert np.allclose(sa.vel, sb.vel, rtol=0, atol=1e-9)
    assert np.allclose(sa.omega_body, sb.omega_body, rtol=0, atol=1e-6)
    ea, eb = a.energy(), b.energy()
    for k in ("total", "dissipated_friction", "dissipated_rolling", "elastic_tangential", "elastic_rolling"):
        assert math.isclose(ea[k], eb[k], rel_tol=1e-9, abs_tol=1e-15), k
    assert a.contact_count() == b.contact_count()


def test_periodic_resort_is_deterministic_across_calls_and_restarts(tmp_path, monkeypatch):
    # the re-sort falls on global step multiples of SORT_INTERVAL: a run split into calls, or restarted
    # from a checkpoint between two re-sorts, renumbers at the same steps and continues bit-identically
    monkeypatch.setattr(simulation_module, "SORT_INTERVAL", 40)
    monkeypatch.setattr(simulation_module, "spatial_order", _scrambled_order)
    state = random_clumps(8, n=640, with_velocity=False)
    s = EngineSettings(gravity=(0.0, 0.0, -200.0), rolling_model="epsd", parallel=False)
    walls = [Plane((0.0, 0.0, -0.007), (0.0, 0.0, 1.0))]
    whole = run(state, s, 130, walls)
    split = Simulation(state, table(), walls, s)
    seen = []
    split.run(30, callback=lambda sim: seen.append(sim.step), chunk=15)  # 15, 30: chunks split at 40 not called
    assert seen == [15, 30]
    split.run(25)  # crosses step 40
    ck = split.save_checkpoint(tmp_path / "ck.npz")
    again = Simulation.load_checkpoint(ck)
    for sim in (split, again):
        sim.run(75)  # crosses 80 and 120
    assert whole.step == split.step == again.step == 130
    assert not np.array_equal(whole.order, Simulation(state, table(), walls, s).order)
    for k in whole.a:
        assert np.array_equal(whole.a[k], split.a[k]), k
        assert np.array_equal(whole.a[k], again.a[k]), k


def _rebound(walls, x0, v0, steps=4000):
    st = spheres([x0], 0.004, SOFT.density, velocities=np.array([v0]))
    sim = Simulation(st, table(0.6, 0.3, 0.0), walls, EngineSettings(gravity=(0.0, 0.0, 0.0)))
    sim.run(steps)
    return sim.a["cvel"][0].copy(), sim.omega_world()[0]


@pytest.mark.parametrize("where", ["face", "edge", "vertex"])
def test_mesh_and_analytic_walls_give_the_same_rebound(where):
    # a 2 x 2 grid of squares (8 triangles) at z = 0; the sphere hits a face, the shared diagonal, or the centre vertex
    xs = np.array([-0.02, 0.0, 0.02])
    verts = np.array([[x, y, 0.0] for y in xs for x in xs])
    faces = []
    for j in range(2):
        for i in range(2):
            a, b, c, d = j * 3 + i, j * 3 + i + 1, (j + 1) * 3 + i + 1, (j + 1) * 3 + i
            faces += [[a, b, c], [a, c, d]]
    mesh = TriangleMesh(verts, np.array(faces))
    x0 = {"face": [0.013, 0.004, 0.0045], "edge": [0.01, 0.01, 0.0045], "vertex": [0.0, 0.0, 0.0045]}[where]
    v0 = [0.05, -0.03, -0.4]
    vm, wm = _rebound([mesh], x0, v0)
    vp, wp = _rebound([Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))], x0, v0)
    vb, wb = _rebound([BoundedPlane((0.0, 0.0, 0.0), (0, 0, 1), (1, 0, 0), (0.02, 0.02))], x0, v0)
    assert vp[2] > 0
    assert np.allclose(vm, vp, rtol=0, atol=1e-12)
    assert np.allclose(wm, wp, rtol=0, atol=1e-9)
    assert np.allclose(vb, vp, rtol=0, atol=1e-12)


def test_cylinder_wall_and_its_mesh_rebound_like_a_plane():
    # the inside of a wide cylinder is locally flat for a small sphere (R* = r at a wall)
    cyl = Cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.5, 0.2)
    v0 = [0.4, 0.0, 0.0]
    vc, _ = _rebound([cyl], [0.5 - 0.0045, 0.0, 0.0], v0)
    vp, _ = _rebound([Plane((0.5, 0.0, 0.0), (-1.0, 0.0, 0.0))], [0.5 - 0.0045, 0.0, 0.0], v0)
    assert vc[0] < 0
    assert np.allclose(vc, vp, rtol=1e-9, atol=1e-12)


def test_moving_wall_pushes_and_energy_books_balance():
    st = spheres([[0.0, 0.0, 0.0041]], 0.004, SOFT.density)
    floor = Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), motion=Motion(velocity=(0.0, 0.0, 0.05)))
    sim = Simulation(st, table(0.5, 0.4, 0.1), [floor], EngineSettings())
    e0 = sim.energy()["total"]
    sim.run(6000)
    e = sim.energy()
    assert sim.a["cvel"][0, 2] == pytest.approx(0.05, rel=0.05)
    assert e["wall_work"] > 0
    assert abs(e["total"] - e0) < 0.02 * (e["wall_work"] + abs(e0))


def test_energy_balance_of_an_oblique_bounce_with_friction():
    st = spheres([[0.0, 0.0, 0.02]], 0.004, SOFT.density, velocities=np.array([[0.5, 0.0, -0.5]]))
    sim = Simulation(st, table(0.5, 0.3, 0.05), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))],
                     EngineSettings(time_step_fraction=0.05))
    e0 = sim.energy()["total"]
    sim.run(20000)
    e = sim.energy()
    assert e["dissipated_damping"] > 0 and e["dissipated_friction"] > 0 and e["dissipated_rolling"] > 0
    # the balance closes to the integration error of the damping power (velocities at half steps)
    assert abs(e["total"] / e0 - 1) < 0.02


def test_settings_are_strict(tmp_path):
    p = tmp_path / "engine.toml"
    p.write_text('rolling_model = "epsd"\nclip_tension = true\ngravity = [0, 0, -9.8]\n')
    s = load_settings(p)
    assert s.rolling_model == "epsd" and s.clip_tension and s.gravity == (0.0, 0.0, -9.8)
    p.write_text('rolling_modle = "epsd"\n')
    with pytest.raises(FileFormatError, match="rolling_modle"):
        load_settings(p)
    p.write_text('[engine]\nrolling_model = "spring"\n')
    with pytest.raises(FileFormatError, match="rolling_model"):
        load_settings(p)
    with pytest.raises(InputError, match="0.5"):
        EngineSettings(time_step_fraction=0.6)


def test_time_step_limits_and_contact_time_warning():
    st = spheres([[0.0, 0.0, 0.0]], 0.004, SOFT.density)
    sim = Simulation(st, table(), [], EngineSettings())
    # Rayleigh step computed here independently
    G = SOFT.youngs_modulus / (2 * 1.3)
    dtR = math.pi * 0.004 * math.sqrt(SOFT.density / G) / (0.1631 * 0.3 + 0.8766)
    assert sim.dt == pytest.approx(0.2 * dtR, rel=1e-12)
    with pytest.raises(InputError, match="Rayleigh"):
        Simulation(st, table(), [], EngineSettings(time_step=0.6 * dtR))
    warn = Simulation(st, table(), [], EngineSettings(time_step=0.35 * dtR, max_impact_speed=50.0))
    assert any("Rayleigh" in w for w in warn.warnings) and any("steps" in w for w in warn.warnings)


def test_runaway_raises_with_a_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setenv("GINGERCAL_CHECKPOINT_DIR", str(tmp_path))
    st = spheres([[0.0, 0.0, 0.0]], 0.004, SOFT.density, velocities=np.array([[3.0, 0.0, 0.0]]))
    sim = Simulation(st, table(), [], EngineSettings(max_speed=2.0, check_interval=10))
    with pytest.raises(SimulationError, match="max_speed"):
        sim.run(100)
    saved = list(tmp_path.glob("gingercal-unstable-*.npz"))
    assert saved and Simulation.load_checkpoint(saved[0]).step == sim.step


def test_missing_contact_pair_is_an_input_error():
    mats = MaterialTable((SOFT, STEEL), {(0, 0): PairSpec(0.5, 0.5, 0.1)})
    st = spheres([[0.0, 0.0, 0.01]], 0.004, SOFT.density)
    with pytest.raises(InputError, match="steel"):
        Simulation(st, mats, [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))])


def test_neighbour_capacity_grows_inside_a_run():
    rng = np.random.default_rng(11)
    pos = rng.uniform(0, 0.02, (150, 3))
    st = spheres(pos, 0.003, SOFT.density)
    sim = Simulation(st, table(), [], EngineSettings(gravity=(0.0, 0.0, 0.0), skin=0.01))
    assert sim.a["pair_j"].shape[0] >= sim.a["row_start"][-1] > 8 * 150


def _sphere_pile(seed=4, n=180):
    # single spheres (csph = 1) and a few three-sphere clumps dropped into a cylinder on a plane
    rng = np.random.default_rng(seed)
    side = 6
    g = (np.arange(side) - (side - 1) / 2) * 0.0085
    pos = np.stack(np.meshgrid(g, g, np.arange(6) * 0.0085 + 0.005, indexing="ij"), -1).reshape(-1, 3)[:n]
    pos += rng.uniform(-0.0008, 0.0008, pos.shape)
    tpl = [ClumpTemplate.sphere(0.004, SOFT.density),
           ClumpTemplate(np.array([[0.002, 0, 0], [-0.002, 0, 0], [0, 0.0015, 0]]), np.array([0.003, 0.003, 0.002]),
                         3e-4, np.array([6e-10, 9e-10, 1.2e-9]))]
    kind = (rng.uniform(size=n) < 0.1).astype(np.int64)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    state = assemble(tpl, kind, pos, q, rng.normal(0, 0.2, (n, 3)), rng.normal(0, 20.0, (n, 3)))
    walls = [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), Cylinder((0.0, 0.0, 0.05), (0.0, 0.0, 1.0), 0.03, 0.1)]
    return state, walls


@pytest.mark.parametrize("model", ["cdt", "epsd"])
def test_the_sphere_path_matches_the_general_clump_path(model):
    # a clump of one sphere at its centre of mass is placed at the clump's position and its contacts
    # take the lever arm from the contact geometry; the general path (csph = 0) rotates its zero offset
    # and measures the arm: the same physics, to round-off
    state, walls = _sphere_pile()
    s = EngineSettings(gravity=(0.0, 0.0, -60.0), rolling_model=model, parallel=False)
    fast = Simulation(state, table(mur=0.2), walls, s)
    assert 0 < int(fast.a["csph"].sum()) < state.n_clumps  # spheres marked, the clumps not
    general = Simulation(state, table(mur=0.2), walls, s)
    general.a["csph"][:] = 0
    for sim in (fast, general):
        sim.run(250)  # the piles part by chaos later (cdt: 1e-5 m by step 750), round-off apart until then
    assert fast.contact_count() > 40 and int(fast.a["wall_start"][-1]) > 20
    assert np.allclose(fast.a["cpos"], general.a["cpos"], rtol=0, atol=1e-13)
    assert np.allclose(fast.a["cw"], general.a["cw"], rtol=0, atol=1e-9 * np.abs(general.a["cw"]).max())
    ef, eg = fast.energy(), general.energy()
    assert math.isclose(ef["dissipated_rolling"], eg["dissipated_rolling"], rel_tol=1e-12)
    assert ef["dissipated_rolling"] > 0


@pytest.mark.parametrize("model", ["cdt", "cdt_liggghts", "epsd"])
def test_the_plain_force_kernels_equal_the_general_ones_with_the_optional_laws_off(model):
    # the stepping loop calls clones of the force kernels with the optional laws compiled out
    # (forces._OPTIONAL) when none is on; on the same state they must give the same bits
    import inspect

    from gingercal.dem.kernels import forces, stepper

    state, walls = _sphere_pile()
    sim = Simulation(state, table(mur=0.2), walls, EngineSettings(gravity=(0.0, 0.0, -60.0), rolling_model=model))
    sim.run(150)
    assert sim.contact_count() > 40 and int(sim.a["wall_start"][-1]) > 20
    s = sim.settings
    scalars = dict(dt=sim.dt, model=s.rolling_code, clip=s.clip_tension, epsd_damping=s.epsd_damping,
                   rolling_hist=model == "epsd", alpha=0.0, vref=1.0, kappa=1.0, gx=0.0, gy=0.0,
                   gz=-60.0)
    written = ["ht", "hr", "pair_f", "pair_tj", "sf", "st", "esph", "wht", "whr", "wact", "cvel", "cL", "cforce",
               "ctorque"]
    start = {k: sim.a[k].copy() for k in written}
    results = []
    for pair, kick in [(forces.pair_forces, forces.sphere_forces_kick),
                       (stepper.pair_forces_plain, stepper.sphere_forces_kick_plain)]:
        for k in written:
            sim.a[k][...] = start[k]
        for f in (pair, kick):
            f(*[sim.a[k] if k in sim.a else scalars[k] for k in inspect.signature(f.py_func).parameters])
        results.append({k: sim.a[k].copy() for k in written})
    general, plain = results
    assert np.abs(general["pair_f"]).max() > 0 and np.abs(general["cforce"]).max() > 0
    for k in written:
        assert np.array_equal(general[k], plain[k]), k


def _single_sphere_pile(seed=6, n=240, uniform=False):
    # single spheres only (every clump csph, isotropic: the vectorised kernels), two radii and two particle
    # materials (uniform: one of each, as S2), dropped into a cylinder on a plane with some spin
    rng = np.random.default_rng(seed)
    g = (np.arange(7) - 3) * 0.0085
    pos = np.stack(np.meshgrid(g, g, np.arange(8) * 0.0085 + 0.005, indexing="ij"), -1).reshape(-1, 3)
    pos = pos[np.hypot(pos[:, 0], pos[:, 1]) < 0.026][:n]
    pos += rng.uniform(-0.0008, 0.0008, pos.shape)
    radii = np.where(rng.uniform(size=len(pos)) < 0.3, 0.0032, 0.004)
    if uniform:
        radii[:] = 0.004
    st = spheres(pos, radii, SOFT.density, velocities=rng.normal(0, 0.2, pos.shape), omega=rng.normal(0, 20.0, pos.shape))
    st.sphere_material[:] = (rng.uniform(size=len(pos)) < 0.5).astype(st.sphere_material.dtype)
    if uniform:
        st.sphere_material[:] = 0
    soft2 = SolidSpec("soft2", 1200.0, 2.0e7, 0.35)
    mats = MaterialTable((SOFT, soft2, STEEL), {(0, 0): PairSpec(0.5, 0.4, 0.2), (0, 1): PairSpec(0.4, 0.5, 0.1),
                                               (1, 1): PairSpec(0.3, 0.6, 0.3), (0, 2): PairSpec(0.5, 0.4, 0.2),
                                               (1, 2): PairSpec(0.6, 0.3, 0.0)})
    walls = [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material=2),
             Cylinder((0.0, 0.0, 0.05), (0.0, 0.0, 1.0), 0.03, 0.1, material=2)]
    return st, mats, walls


@pytest.mark.parametrize("parallel", [False, True])
def test_the_near_list_leaves_a_run_bit_identical(parallel, tmp_path):
    # the spheres' pair kernel computes the near list's pairs only (stepper.run_steps); a pair left out adds exact
    # zeros to every sum, so a run ends with the bits of one whose kernel computes every listed pair (an infinite
    # margin), across calls, rebuilds, near lists made as the spheres move, and a restart
    st, mats, walls = _single_sphere_pile()
    sims = []
    for margin in (None, math.inf):
        sim = Simulation(st, mats, walls, EngineSettings(gravity=(0.0, 0.0, -60.0), rolling_model="cdt_liggghts",
                                                         parallel=parallel))
        if margin is not None:
            sim.near_margin = margin
        for _ in range(3):
            sim.run(200)
        sims.append(sim)
    near, whole = sims
    near.save_checkpoint(tmp_path / "c.npz")
    near = Simulation.load_checkpoint(tmp_path / "c.npz")
    for sim in (near, whole):
        sim.run(300)
    npairs = int(whole.a["row_start"][-1])
    assert near.rebuilds == whole.rebuilds > 3 and near.near_lists > near.rebuilds
    assert near.contact_count() > 100 and npairs > near.contact_count() + 100  # pairs left out, every call
    for k in ("cpos", "cquat", "cvel", "cL", "cforce", "ctorque", "esph", "wht", "row_start"):
        assert np.array_equal(near.a[k], whole.a[k]), k
    for k in ("pair_j", "pair_i", "ht", "pair_f", "pair_tj"):  # the whole list's arrays after each call, as before
        assert np.array_equal(near.a[k][:npairs], whole.a[k][:npairs]), k
    assert np.array_equal(near.a["tstart"], whole.a["tstart"])
    assert np.array_equal(near.a["tlist"][:npairs], whole.a["tlist"][:npairs])
    assert near.energy() == whole.energy()
    with pytest.raises(ValueError, match="near_margin must be positive"):
        whole.near_margin = 0.0


@pytest.mark.parametrize("parallel", [False, True])
def test_stepping_on_from_the_completion_leaves_a_run_bit_identical(parallel, tmp_path):
    # with walls that do not move, the spheres' completion of a step goes on to the next step's kick, drift,
    # placement and its part of the rebuild check (stepper.run_steps); a step that ends with the NaN and speed check
    # does not, so with check_interval = 1 no step does: both runs must end with the same bits, across calls,
    # rebuilds and a restart
    st, mats, walls = _single_sphere_pile()
    sims = []
    for interval in (100, 1):
        sim = Simulation(st, mats, walls, EngineSettings(gravity=(0.0, 0.0, -60.0), rolling_model="cdt_liggghts",
                                                         parallel=parallel, check_interval=interval))
        for _ in range(3):
            sim.run(250)
        sims.append(sim)
    fused, plain = sims
    assert fused.near_lists == plain.near_lists  # the same checks' decisions (a restart resets the margin: not after)
    fused.save_checkpoint(tmp_path / "c.npz")
    fused = Simulation.load_checkpoint(tmp_path / "c.npz")
    for sim in (fused, plain):
        sim.run(300)
    assert plain.fused_steps == 0 and fused.fused_steps > 900  # all but each call's last and the checks' steps
    assert fused.rebuilds == plain.rebuilds > 3
    for k in ("cpos", "cquat", "cvel", "cL", "cw", "sx", "cforce", "ctorque", "cbox", "esph", "wht", "row_start"):
        assert np.array_equal(fused.a[k], plain.a[k]), k
    npairs = int(plain.a["row_start"][-1])
    for k in ("pair_j", "ht", "pair_f", "pair_tj"):
        assert np.array_equal(fused.a[k][:npairs], plain.a[k][:npairs]), k
    assert fused.energy() == plain.energy()
    # a wall that moves: no step goes on from the one before
    moving = Simulation(st, mats, walls, EngineSettings(gravity=(0.0, 0.0, -60.0), parallel=parallel))
    moving.set_wall_motion(1, velocity=(0.0, 0.0, 0.01))
    moving.run(200)
    assert moving.fused_steps == 0


def _hedgehog(n=300):
    # one large sphere (index 0: its row of the half list holds every pair) with n small ones on a shell
    # around it, pressed in, spinning: a row longer than PAIR_CHUNK, so chunks cut it
    k = np.arange(n) + 0.5
    theta = np.arccos(1.0 - 2.0 * k / n)
    phi = math.pi * (1.0 + math.sqrt(5.0)) * k
    shell = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    rng = np.random.default_rng(8)
    pos = np.concatenate([[[0.0, 0.0, 0.0]], shell * (0.054 + rng.uniform(-0.0004, 0.0002, (n, 1)))])
    radii = np.concatenate([[0.05], np.full(n, 0.004)])
    vel = np.concatenate([[[0.0, 0.0, 0.0]], -0.05 * shell + rng.normal(0, 0.05, (n, 3))])
    st = spheres(pos, radii, SOFT.density, velocities=vel, omega=rng.normal(0, 20.0, (n + 1, 3)))
    return st, table(mur=0.2), []


@pytest.mark.parametrize("scene", ["pile", "uniform", "hedgehog"])
@pytest.mark.parametrize("model,clip", [("cdt", False), ("cdt_liggghts", False), ("cdt_liggghts", True)])
def test_the_vectorised_sphere_pair_kernel_is_bit_identical_to_the_plain_one(scene, model, clip):
    # a system of single spheres takes forces.pair_forces_spheres (chunks of PAIR_CHUNK pairs, computed
    # branch-free, then summed row by row); on the same state it must give the bits of pair_forces_plain,
    # with chunks that cut rows, rows without pairs, listed pairs that do not touch; spheres of one material and
    # size (the uniform pile, S2) read the radius and mass once
    import inspect

    from gingercal.dem.kernels import forces, integrate, stepper

    st, mats, walls = _hedgehog() if scene == "hedgehog" else _single_sphere_pile(uniform=scene == "uniform")
    g = (0.0, 0.0, 0.0) if scene == "hedgehog" else (0.0, 0.0, -60.0)
    sim = Simulation(st, mats, walls, EngineSettings(gravity=g, rolling_model=model, clip_tension=clip))
    sim.run(3 if scene == "hedgehog" else 1200)
    a = sim.a
    assert integrate.all_plain_spheres(a["csph"], a["cinertia"])
    npairs = int(a["row_start"][-1])
    rows = np.diff(a["row_start"])
    assert npairs > 2 * forces.PAIR_CHUNK and 100 < sim.contact_count() < npairs
    # the stepping loop keeps each pair's row (what the vectorised kernel reads sphere i from)
    assert np.array_equal(a["pair_i"][:npairs], np.repeat(np.arange(rows.size), rows))
    if scene == "hedgehog":
        assert rows[0] > forces.PAIR_CHUNK
    else:
        assert (rows == 0).any()
    s = sim.settings
    # the pile has two particle materials (the tables gathered pair by pair), the hedgehog and the uniform pile one
    # (read once), and the uniform pile one radius and mass
    mat1 = int(forces.single_material(a["smat"]))
    uni = mat1 >= 0 and bool(forces.uniform_spheres(a["sr"], a["cmass"]))
    assert (mat1 < 0) == (scene == "pile") and uni == (scene == "uniform")
    scalars = dict(dt=sim.dt, model=s.rolling_code, clip=s.clip_tension, epsd_damping=0.0, rolling_hist=False,
                   alpha=0.0, vref=1.0, kappa=1.0, mat1=mat1, uni=uni)
    flat = {"x": "sx", "v": "cvel", "w": "cw", "h": "ht", "pf": "pair_f", "ptj": "pair_tj"}
    written = ["ht", "pair_f", "pair_tj", "sf", "st", "esph"]
    start = {k: a[k].copy() for k in written}
    results = []
    for f in (stepper.pair_forces_plain, forces.pair_forces_spheres,
              stepper.run_steps_serial.py_func.__globals__["pair_forces_spheres"]):
        for k in written:
            a[k][...] = start[k]
        f(*[scalars[k] if k in scalars else a[flat[k]].reshape(-1) if k in flat else a[k]
            for k in inspect.signature(f.py_func).parameters])
        results.append({k: a[k].copy() for k in written})
    plain = results[0]
    assert np.abs(plain["esph"] - start["esph"]).max() > 0 and np.abs(plain["st"]).max() > 0
    for got in results[1:]:
        for k in written:
            assert np.array_equal(got[k], plain[k]), k


@pytest.mark.parametrize("scene", ["pile", "planes", "hedgehog"])
@pytest.mark.parametrize("model,clip", [("cdt", False), ("cdt_liggghts", False), ("cdt_liggghts", True)])
def test_the_vectorised_sphere_wall_kernel_is_bit_identical_to_the_plain_one(scene, model, clip):
    # single spheres with walls of planes and cylinders (or none) take forces.sphere_forces_kick_spheres (wall
    # contacts in chunks computed branch-free, then each sphere's sums and half kick); on the same state it must
    # give the bits of sphere_forces_kick_plain: the pile with contacts on the floor and the cylinder (lifted and
    # turned; the floor tilts: moving walls do work) and slots out of reach, the pile on two planes alone (every
    # chunk's slots on planes: forces.sphere_walls_chunk_planes), the hedgehog without walls
    import inspect

    from gingercal.dem.kernels import forces, integrate, stepper
    from gingercal.dem.kernels.wall_geometry import CYLINDER, PLANE

    st, mats, walls = _hedgehog() if scene == "hedgehog" else _single_sphere_pile()
    floor = Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material=2,
                  motion=Motion(angular_velocity=(0.3, 0.0, 0.0), pivot=(0.0, 0.0, 0.0)))
    if scene == "pile":
        walls = [floor, Cylinder((0.0, 0.0, 0.05), (0.0, 0.0, 1.0), 0.03, 0.1, material=2,
                                 motion=Motion(velocity=(0.0, 0.0, 0.25), angular_velocity=(0.0, 0.0, 4.0)))]
    elif scene == "planes":
        walls = [floor, Plane((0.037, 0.0, 0.0), (-1.0, 0.1, 0.0), material=2)]
    sim = Simulation(st, mats, walls, EngineSettings(gravity=(0.0, 0.0, -60.0), rolling_model=model, clip_tension=clip))
    sim.run(3 if scene == "hedgehog" else 1200)
    a = sim.a
    assert integrate.all_plain_spheres(a["csph"], a["cinertia"]) and forces.planes_and_cylinders(a["wall_type"])
    s = sim.settings
    # drift False: the wall kernel stops after the half kick (the fused next step: test_stepping_on_...)
    scalars = dict(dt=sim.dt, model=s.rolling_code, clip=s.clip_tension, epsd_damping=0.0, rolling_hist=False,
                   alpha=0.0, vref=1.0, kappa=1.0, gx=0.0, gy=0.0, gz=-60.0, drift=False, wdisp=0.0,
                   keys=a["near_keys"])

    def call(f, flat=()):
        f(*[scalars[k] if k in scalars else a[flat[k]].reshape(-1) if k in flat else a[k]
            for k in inspect.signature(f.py_func).parameters])

    # the pair kernel's share of sf, st (what the wall kernels start from)
    call(stepper.pair_forces_plain)
    written = ["sf", "st", "esph", "wht", "cvel", "cL", "cforce", "ctorque"]
    start = {k: a[k].copy() for k in written}
    flat = {"x": "sx", "cpos": "cpos", "cquat": "cquat", "v": "cvel", "w": "cw", "h": "wht", "cL": "cL",
            "cforce": "cforce", "ctorque": "ctorque", "inertia": "cinertia", "sx_build": "sx_build", "box": "cbox",
            "near_disp": "near_disp"}
    results = []
    for f in (stepper.sphere_forces_kick_plain, forces.sphere_forces_kick_spheres,
              stepper.run_steps_serial.py_func.__globals__["sphere_forces_kick_spheres"]):
        for k in written:
            a[k][...] = start[k]
        call(f, {} if f is stepper.sphere_forces_kick_plain else flat)
        results.append({k: a[k].copy() for k in written})
    # the contacts met: on the floor and the cylinder (its rim's geometry: the test below), and slots out of reach
    plain = results[0]
    if scene == "pile":
        nw = int(a["wall_start"][-1])
        live = a["wact"][:nw] == 1
        kind = a["wall_type"][a["wall_k"][:nw]]
        assert (live & (kind == PLANE)).sum() > 10 and (live & (kind == CYLINDER)).sum() > 3 and (~live).sum() > 10
        assert np.abs(plain["esph"][:, 3] - start["esph"][:, 3]).max() > 0  # work of the moving walls
    elif scene == "planes":
        nw = int(a["wall_start"][-1])
        live = a["wact"][:nw] == 1
        assert np.all(a["wall_type"] == PLANE) and live.sum() > 20 and (~live).sum() > 5
        assert np.abs(plain["esph"][:, 3] - start["esph"][:, 3]).max() > 0
    else:
        assert a["wall_type"].shape[0] == 0 and sim.contact_count() > 100
    for got in results[1:]:
        for k in written:
            assert np.array_equal(got[k], plain[k]), k


def test_the_branch_free_plane_and_cylinder_geometry_gives_the_bits_of_closest():
    # wall_geometry.plane_or_cylinder (the vectorised wall kernel's) against closest, the general kernel's, on
    # points by a tilted plane and all round a cylinder: in the mantle, outside it, on the axis, beyond both ends
    # by the rims
    from numba import njit

    from gingercal.dem.kernels.wall_geometry import CYLINDER, PLANE, closest, plane_or_cylinder
    from gingercal.dem.walls import compile_walls

    @njit(cache=False)
    def both(kind, g, w, x, r, out):
        for k in range(x.shape[0]):
            h1, g1, a0, a1, a2, _f = closest(kind, g[w], x[k, 0], x[k, 1], x[k, 2], r[k], 0.0)
            h2, g2, b0, b1, b2 = plane_or_cylinder(kind, g, w, x[k, 0], x[k, 1], x[k, 2], r[k])
            out[k, 0] = h1
            out[k, 1] = h2
            out[k, 2] = g1 == g2 and a0 == b0 and a1 == b1 and a2 == b2

    geom = compile_walls([Plane((0.01, -0.02, 0.003), (0.1, -0.2, 1.0)),
                          Cylinder((0.001, 0.002, 0.05), (0.05, -0.1, 1.0), 0.03, 0.1)])
    rng = np.random.default_rng(4)
    n = 20000
    r = rng.uniform(0.002, 0.006, n)
    for w, kind in enumerate((PLANE, CYLINDER)):
        assert geom["wall_type"][w] == kind
        if kind == PLANE:
            x = np.column_stack([rng.uniform(-0.05, 0.05, (n, 2)), rng.uniform(-0.01, 0.01, n)])
        else:
            rho = np.concatenate([rng.uniform(0.0, 0.04, n - 10), np.zeros(10)])
            phi = rng.uniform(0.0, 2 * math.pi, n)
            x = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(-0.01, 0.11, n)])
        out = np.zeros((n, 3), dtype=np.bool_)
        both(kind, geom["wall_geom"], w, x, r, out)
        assert np.array_equal(out[:, 0], out[:, 1])
        assert out[:, 0].sum() > 1000 and out[out[:, 0], 2].all()
        if kind == CYLINDER:
            # contacts with the rims: centres beyond an end within r of it
            s = (x - geom["wall_geom"][w, :3]) @ geom["wall_geom"][w, 3:6]
            assert (out[:, 0] & (np.abs(s) > 0.05)).sum() > 50


def test_a_single_sphere_off_its_centre_of_mass_keeps_the_general_path():
    st = spheres(np.array([[0.0, 0.0, 0.01], [0.02, 0.0, 0.01]]), 0.004, SOFT.density)
    st.sphere_offset[1] = (0.001, 0.0, 0.0)  # an eccentric sphere: its centre is not the clump's position
    sim = Simulation(st, table(), [], EngineSettings(gravity=(0.0, 0.0, 0.0)))
    assert sim.a["csph"].tolist() == [1, 0]
    assert np.allclose(sim.sphere_positions()[1], [0.021, 0.0, 0.01])


def _mesh_tube_scene(seed=2):
    # spheres dropped into a tube of long triangles (full-height sides, fan-shaped floor) tilted a little,
    # so that the triangles' grid has to bisect them; the tube turns about its axis
    import trimesh

    tube = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=20)
    tube.apply_translation([0.0, 0.0, 0.06])
    rot = trimesh.transformations.rotation_matrix(0.05, [1.0, 0.0, 0.0])
    tube.apply_transform(rot)
    rng = np.random.default_rng(seed)
    g = (np.arange(5) - 2) * 0.0095
    pos = np.stack(np.meshgrid(g, g, np.arange(5) * 0.0095 + 0.012, indexing="ij"), -1).reshape(-1, 3)
    pos = pos[np.hypot(pos[:, 0], pos[:, 1]) < 0.022] + rng.uniform(-0.0005, 0.0005, (1, 3))
    st = spheres(pos, 0.004, SOFT.density, velocities=rng.normal(0.0, 0.3, pos.shape))
    return st, TriangleMesh(np.asarray(tube.vertices), np.asarray(tube.faces))


def test_a_mesh_found_through_its_triangles_grid_moves_as_when_tested_triangle_by_triangle(monkeypatch):
    # the rebuild finds a mesh's triangles through a grid of proxies (the pieces of each triangle's longest-edge
    # bisection); with every triangle tested one by one instead (MAX_TRIANGLE_PROXIES = 0) the lists hold the
    # same elements, so the run is the same to the bit
    st, mesh = _mesh_tube_scene()
    s = EngineSettings(gravity=(0.0, 0.0, -80.0), skin=0.001, max_impact_speed=1.0)
    sims = []
    for cap in (simulation_module.MAX_TRIANGLE_PROXIES, 0):
        monkeypatch.setattr(simulation_module, "MAX_TRIANGLE_PROXIES", cap)
        sim = Simulation(st, table(), [mesh], s)
        sim.set_wall_motion(0, angular_velocity=(0.0, 0.0, 3.0))
        sims.append(sim)
    grid, plain = sims
    ntri = grid.a["wall_type"].shape[0]
    assert grid.a["wplain"].size == 0 and grid.a["wsph"].size > 3 * ntri  # every triangle cut into pieces
    assert plain.a["wsph"].size == 0 and plain.a["wplain"].size == ntri
    for _ in range(4):
        for sim in sims:
            sim.run(250)
        assert np.array_equal(grid.a["cpos"], plain.a["cpos"]) and np.array_equal(grid.a["cL"], plain.a["cL"])
    assert int(grid.a["wall_start"][-1]) > 20 and grid.contact_count() > 20 and grid.rebuilds > 3


def test_the_triangles_grid_clearance_is_never_above_the_distance_to_an_unlisted_triangle():
    # sclear[s] may exceed the skin only where every triangle the sphere did not list is farther than it (with
    # one sphere size the grid's bound for the triangles it does not visit is the skin itself)
    from gingercal.dem.kernels.wall_geometry import closest, to_reference

    st, mesh = _mesh_tube_scene(seed=5)
    sim = Simulation(st, table(), [mesh], EngineSettings(gravity=(0.0, 0.0, -80.0), skin=0.001, max_impact_speed=1.0))
    sim.set_wall_motion(0, angular_velocity=(0.0, 0.0, 3.0))
    sim.run(300)
    sim.run(1)  # (the lists and clearances are those of the last rebuild)
    a = sim.a
    assert sim.rebuilds > 1
    x, r = a["sx_build"], a["sr"]
    near = 0
    for i in range(x.shape[0]):
        listed = set(a["wall_k"][a["wall_start"][i]:a["wall_start"][i + 1]].tolist())
        y = to_reference(0, x[i, 0], x[i, 1], x[i, 2], a["build_rot"], a["body_pivot0"], a["build_pivot"])
        gaps = [abs(closest(a["wall_type"][w], a["wall_geom"][w], *y, r[i], 0.001)[1]) - r[i]
                for w in range(a["wall_type"].shape[0]) if w not in listed]
        assert 0.001 <= a["sclear"][i] <= min(gaps) + 1e-15
        near += min(gaps) < 0.001 + 0.004  # within the skin and a proxy radius: what a lax bound would miss
    assert near > 10


def test_triangles_are_cut_into_pieces_no_longer_than_the_reach():
    tri = np.array([[[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.004, 0.0]],  # long and thin
                    [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]],
                    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])  # a floor: too many pieces
    pieces = simulation_module._bisect_triangles(tri, 0.005, 1024)
    assert pieces[2] is None
    for t, p in zip(tri[:2], pieces[:2]):
        edges = np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2)
        assert edges.max() <= 0.005
        area = lambda q: 0.5 * np.linalg.norm(np.cross(q[..., 1, :] - q[..., 0, :], q[..., 2, :] - q[..., 0, :]),  # noqa: E731
                                               axis=-1)
        assert area(p).sum() == pytest.approx(area(t), rel=1e-12)
    assert 60 <= pieces[0].shape[0] <= 1024


def test_parallel_rebuild_with_walls_is_bit_identical_to_the_serial_one():
    # the parallel rebuild scans pairs and wall candidates once into arenas (tlist, wscratch), the
    # serial one with running offsets: the same lists, histories and trajectories
    state, walls = _sphere_pile(seed=9)
    runs = []
    for par in (False, True):
        sim = Simulation(state, table(mur=0.2), walls, EngineSettings(gravity=(0.0, 0.0, -60.0), parallel=par))
        sim.run(400)
        runs.append(sim)
    ser, par = runs
    assert ser.rebuilds > 5 and int(ser.a["wall_start"][-1]) > 20
    n, nw = int(ser.a["row_start"][-1]), int(ser.a["wall_start"][-1])
    for k in ("cpos", "cquat", "cvel", "cL", "esph"):
        assert np.array_equal(ser.a[k], par.a[k]), k
    for k, lim in (("pair_j", n), ("ht", n), ("wall_k", nw), ("wht", nw)):
        assert np.array_equal(ser.a[k][:lim], par.a[k][:lim]), k
    assert np.array_equal(ser.a["wall_start"], par.a["wall_start"])


@pytest.mark.parametrize("scene", ["pile", "cluster"])
@pytest.mark.parametrize("broad", [False, True])
def test_lazy_rebuilds_give_the_trajectory_of_a_rebuild_at_every_step(broad, scene):
    # The rebuild trigger (relative displacements, each clump's clearance to the walls it did not list, the
    # walls' own motion) must never let a contact start unlisted.  Histories end with their contacts, so
    # when the lists are rebuilt is invisible: a run that rebuilds at every step is the oracle, through the
    # clumps' broad phase or the spheres' grid; with the cylinder lifted through a pile, and for clumps
    # flying into each other without walls (both fail with a pair rule 10x too lax and no wall rule: checked).
    if scene == "pile":
        state, walls = _sphere_pile(seed=6)
        s = EngineSettings(gravity=(0.0, 0.0, -60.0), parallel=False, broad_phase=broad)
    else:
        state, walls = random_clumps(1), []
        s = EngineSettings(gravity=(0.0, 0.0, 0.0), parallel=False, broad_phase=broad, skin=0.0005)
    lazy = Simulation(state, table(mur=0.2), walls, s)
    eager = Simulation(state, table(mur=0.2), walls, s)
    assert (lazy.a["cbr"].shape[0] > 0) == broad
    if walls:
        for sim in (lazy, eager):
            sim.set_wall_motion(1, velocity=(0.0, 0.0, 0.3))
    lazy.run(500)
    for _ in range(500):
        eager._info[6] = 1  # force a rebuild at the next step
        eager.run(1)
    assert eager.rebuilds > 500 > 4 * lazy.rebuilds > 0
    assert lazy.contact_count() > (20 if walls else 3)
    assert int(lazy.a["wall_start"][-1]) > 10 or not walls
    for k in ("cpos", "cquat", "cvel", "cL", "esph"):
        assert np.array_equal(lazy.a[k], eager.a[k]), k


def test_a_column_falling_as_one_is_not_rebuilt():
    # 294 spheres in free fall move far but not closer to each other: after the first build no rebuild (the
    # rule of twice the largest displacement would rebuild every ~skin / (2 v dt) steps)
    g = np.arange(7) * 0.01
    pos = np.stack(np.meshgrid(g, g, g[:6], indexing="ij"), -1).reshape(-1, 3)
    sim = Simulation(spheres(pos, 0.002, SOFT.density), table(), [], EngineSettings(gravity=(0.0, 0.0, -9.81)))
    sim.run(2000)
    assert sim.time > 0.01 and float(np.abs(sim.a["cvel"][:, 2]).min()) * sim.time > 0.01 > sim.skin
    assert sim.rebuilds == 1
    sim.set_velocities([0], velocity=(0.0, 0.0, 1.0))  # one sphere rising through the column: rebuilds again
    sim.run(200)
    assert sim.rebuilds > 1


def _drifting_swarm(seed=3):
    # a resting block of spheres and, 0.2 m from it, a swarm drifting at 0.5 m/s whose spheres jostle each other
    rng = np.random.default_rng(seed)
    g = np.arange(5) * 0.0102
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pos = np.concatenate([lattice, lattice + [0.2, 0.0, 0.0]])
    vel = np.zeros_like(pos)
    vel[lattice.shape[0]:] = [0.5, 0.0, 0.0] + rng.normal(0.0, 0.03, (lattice.shape[0], 3))
    return spheres(pos, 0.005, SOFT.density, velocities=vel)


@pytest.mark.parametrize("parallel", [False, True])
def test_the_local_rebuild_rule_spares_rebuilds_and_keeps_the_trajectory(parallel):
    # The global bound (twice the largest displacement) rebuilds every ~skin / (2 v dt) steps while the swarm drifts;
    # region by region (integrate.local_pair_spans) its cubes move together and far from the block, so the lists
    # are rebuilt when the swarm has moved ~r + skin (the gap of spheres of cubes apart) or its spheres jostled a skin
    # apart. Against a rebuild at every step: the same trajectory, bit for bit, contacts included.
    state = _drifting_swarm()
    s = EngineSettings(gravity=(0.0, 0.0, 0.0), parallel=parallel)
    lazy = Simulation(state, table(), [], s)
    eager = Simulation(state, table(), [], s)
    steps = 1200
    lazy.run(steps)
    for _ in range(steps):
        eager._info[6] = 1
        eager.run(1)
    drift = 0.5 * steps * lazy.dt
    global_rule = drift / (lazy.skin / 2)  # rebuilds the global bound alone would make
    assert drift > 4 * (0.005 + lazy.skin)
    assert 1 < lazy.rebuilds < global_rule / 3, (lazy.rebuilds, global_rule)
    # the measure is taken again only when the spheres may have moved its slack since (the speed bound)
    assert 0 < lazy.local_checks < lazy.local_spared / 2, (lazy.local_checks, lazy.local_spared)
    assert np.count_nonzero(lazy.a["esph"][:, 0]) > 20  # spheres of the swarm met (damping dissipated)
    for k in ("cpos", "cquat", "cvel", "cL", "esph"):
        assert np.array_equal(lazy.a[k], eager.a[k]), k


def test_a_checkpoint_from_before_the_scratch_arrays_continues_bit_identically(tmp_path):
    # checkpoints written before tlist held the rebuild's arenas and before wscratch, csph and cwn existed
    state, walls = _sphere_pile(seed=2)
    sim = Simulation(state, table(mur=0.2), walls, EngineSettings(gravity=(0.0, 0.0, -60.0), parallel=True))
    sim.run(200)
    path = sim.save_checkpoint(tmp_path / "new.npz")
    with np.load(path) as z:
        old = {k: z[k] for k in z.files if k not in ("a_wscratch", "a_csph", "a_cwn", "a_cbr", "a_cid", "a_cgrid",
                                                     "a_ccell_of", "a_ccell_start", "a_ccell_list", "a_ccell_xyz",
                                                     "a_cc_start", "a_cc_list", "a_cbox", "a_cclear", "a_sclear")}
    old["a_tlist"] = old["a_tlist"][: old["a_pair_j"].shape[0]]
    # ... and before the grid's arrays, the per-sphere counts and the input order were int32
    int32 = ("cell_of", "cell_start", "cell_list", "cell_xyz", "counts", "tcount", "wcounts", "order")
    assert all(sim.a[k].dtype == np.int32 for k in int32)
    for k in int32:
        old[f"a_{k}"] = old[f"a_{k}"].astype(np.int64)
    np.savez(tmp_path / "old.npz", **old)
    again = Simulation.load_checkpoint(tmp_path / "old.npz")
    assert again.a["tlist"].shape == sim.a["tlist"].shape and again.a["csph"].tolist() == sim.a["csph"].tolist()
    assert all(again.a[k].dtype == np.int32 for k in int32)  # else every kernel compiles again for them
    sim.run(300)
    again.run(300)
    assert sim.rebuilds > 3
    for k in ("cpos", "cquat", "cvel", "cL", "cw", "cwn", "ht", "wht", "esph"):
        assert np.array_equal(sim.a[k], again.a[k]), k
