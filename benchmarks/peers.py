"""gingercal beside the reference peers (LIGGGHTS 3.8, Yade) on the scenes of shared/spec/peers.md.

S1 drop (one sphere R 10 mm, bottom 200 mm above a steel plane: rebound height and contact time; and
with gravity off the contact-level restitution), S2 repose (N spheres R 10 mm from the shared initial
packing, settle in a ∅300 mm cylinder, lift it at 1 m/s, settle to 4 s: stepping time per sphere-step
and the repose angle from the shared analysis script), S3 (500 clumps of the shared 10-sphere
template, 0.5 s: stepping time).  Stepping time excludes set-up and compilation, as for the peers.

When ``liggghts`` is on the PATH, the peers' own decks (shared/peers/liggghts, run from a copy of
shared/peers in a temporary folder) run on S2 and S3, serial and ``mpirun -np 2`` (when ``mpirun``
is there), alternated with gingercal's runs: each repeat runs gingercal, then LIGGGHTS serial, then
LIGGGHTS -np 2, then (when ``yade`` is on the PATH) Yade -j2 on S2 at N = 2000 and on S3.
LIGGGHTS' stepping time is the sum of its "Loop time" lines (as the peers'
collect_results.py), per sphere-step.  The bar of the engine issue is printed with the ratio
gingercal / bar (<= 1 meets it): half of the faster LIGGGHTS configuration's median.  Without
LIGGGHTS the script says so and prints the figures the peers gave on this machine
(shared/peers/results-2026-12-14.json) for reference.  Yade's stepping time is the wall time inside its
``O.run`` calls (its deck's yade_log.json), and its bar a tenth of its median (issue 4: S2 at N = 2000, and S3).

Run:  .venv/bin/python benchmarks/peers.py [--scenes s1 s2 s3] [--n 2000 8000] [--seeds 1] [--repeats 3]
      [--no-peer] [--peer-np 1 2] [--parallel auto|on|off] [--no-yade] [--yade-threads 2] [--yade-max-n 2000]
      [--s2-skin 0.004] [--s3-skin 0.004] [--peer-s3-skin SKIN]

Verlet skins: both engines run at the same skin, 4 mm on both scenes (the skin does not change the physics, only
how often the neighbour lists are rebuilt and how many non-touching pairs they hold). That is the S2 deck's; the
S3 deck has 2 mm. On S3 gingercal runs ~8 % faster at 4 mm than at 2 mm, and LIGGGHTS -np 2, the configuration
the bar takes, about as fast (serial ~20 % slower; docs/engine.md, session 20). ``--s3-skin 0.002`` runs both at
the deck's skin; ``--peer-s3-skin`` sets LIGGGHTS' alone.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PEERS = ROOT.parent / "shared" / "peers"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(PEERS / "common"))

import params as P  # noqa: E402  (the peers' shared scene parameters)

from gingercal.dem.contact_params import MaterialTable, PairSpec, SolidSpec  # noqa: E402
from gingercal.dem.settings import EngineSettings  # noqa: E402
from gingercal.dem.simulation import Simulation  # noqa: E402
from gingercal.dem.state import ClumpTemplate, assemble, spheres  # noqa: E402
from gingercal.dem.walls import Cylinder, Plane  # noqa: E402


def materials() -> MaterialTable:
    return MaterialTable((SolidSpec("ginger", P.RHO_P, P.E_P, P.NU_P), SolidSpec("steel", P.RHO_S, P.E_S, P.NU_S)),
                         {(0, 0): PairSpec(P.E_PP, P.MU_PP, P.MUR_PP), (0, 1): PairSpec(P.E_PW, P.MU_PW, P.MUR_PW)})


# -- S1 -----------------------------------------------------------------------------------------


def s1(rolling: str) -> dict:
    """Drop from 200 mm: rebound height, contact time, apparent e = sqrt(h_r/h_d); gravity-off velocity ratio."""
    out = {}
    r = P.R
    h = 0.200
    for gravity in (True, False):
        v0 = 0.0 if gravity else math.sqrt(2 * P.G_ACC * h)
        st = spheres([[0.0, 0.0, r + (h if gravity else 1e-4)]], r, P.RHO_P, velocities=np.array([[0, 0, -v0]]))
        # a fine step (as the peers' S1 runs): 2 % of Rayleigh
        settings = EngineSettings(rolling_model=rolling, time_step_fraction=0.02,
                                  gravity=(0.0, 0.0, -P.G_ACC if gravity else 0.0), max_impact_speed=2.0)
        sim = Simulation(st, materials(), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))], settings)
        t_in = t_out = None
        zmax_after = -1.0
        prev_d = r - sim.a["cpos"][0, 2]
        while sim.time < (0.6 if gravity else 0.01):
            # one step at a time near the wall; entry and exit interpolated linearly (as drop_analysis.py)
            sim.run(1 if prev_d > -0.002 else 20)
            d = r - sim.a["cpos"][0, 2]
            if t_in is None and d > 0 >= prev_d:
                t_in = sim.time - sim.dt * d / (d - prev_d)
            if t_in is not None and t_out is None and d <= 0 < prev_d:
                t_out = sim.time - sim.dt * d / (d - prev_d)
                v_out = sim.a["cvel"][0, 2]
            if t_out is not None:
                zmax_after = max(zmax_after, sim.a["cpos"][0, 2])
                if not gravity or sim.a["cvel"][0, 2] < 0:
                    break
            prev_d = d
        if gravity:
            out["s1_rebound_height_m"] = zmax_after - r
            out["s1_apparent_e"] = math.sqrt((zmax_after - r) / h)
            out["s1_contact_time_s"] = t_out - t_in
        else:
            out["gravity_off_e"] = v_out / v0
            out["gravity_off_contact_time_s"] = t_out - t_in
    return out


# -- S2 -----------------------------------------------------------------------------------------


def s2_simulation(n: int, seed: int, rolling: str, workdir: Path, parallel: bool | None = None,
                  skin: float = 0.004) -> tuple[Simulation, dict, float]:
    """The S2 set-up on the shared initial packing of ``seed``: the simulation, the packing's metadata, set-up time."""
    init = workdir / f"init_{n}_{seed}"
    subprocess.run([sys.executable, str(PEERS / "common" / "gen_init.py"), str(n), str(init), "--seed", str(seed)],
                   check=True, capture_output=True)
    xyzr = np.loadtxt(init / "init.xyzr")
    meta = json.loads((init / "init.json").read_text())
    st = spheres(xyzr[:, :3], xyzr[:, 3], P.RHO_P)
    height = max(P.CYL_H, float(xyzr[:, 2].max() + 2 * P.R))  # the fill extension of tall columns, as one wall
    cyl = Cylinder((0.0, 0.0, height / 2), (0.0, 0.0, 1.0), P.CYL_D / 2, height)
    settings = EngineSettings(rolling_model=rolling, time_step=P.dt_s2(), skin=skin, max_impact_speed=1.0,
                              parallel=parallel)
    t0 = time.perf_counter()
    sim = Simulation(st, materials(), [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), cyl], settings)
    return sim, meta, time.perf_counter() - t0


def run_chunks(sim: Simulation, steps: int, chunk: int | None):
    """Run ``steps`` steps in calls of at most ``chunk`` (None: one call), yielding after each."""
    while steps > 0:
        k = steps if chunk is None else min(chunk, steps)
        sim.run(k)
        steps -= k
        yield k


def s2_schedule(sim: Simulation, meta: dict, total: float = 4.0, chunk: int | None = None):
    """S2 after its first step: settle, lift the cylinder at 1 m/s, stop it, settle to ``total`` s; yields the
    number of steps of each call of ``sim.run`` (at most ``chunk``), so runs can be interleaved."""
    t_settle = min(max(1.0, 2.5 * math.sqrt(2 * meta["column_height_m"] / P.G_ACC)), total)
    n_total = int(math.ceil(total / sim.dt))
    n1 = int(math.ceil(t_settle / sim.dt))
    yield from run_chunks(sim, n1 - 1, chunk)
    zmax = float((sim.a["sx"][:, 2] + sim.a["sr"]).max())
    sim.set_wall_motion(1, velocity=(0.0, 0.0, P.LIFT_V))
    # lift until the bottom edge is 30 mm above the highest particle top
    n2 = int(math.ceil((zmax + 0.01 + 0.03) / P.LIFT_V / sim.dt))
    yield from run_chunks(sim, n2, chunk)
    # the cylinder is now clear of the pile; stop it (LIGGGHTS unfixes it): a moving wall would keep
    # triggering neighbour-list rebuilds
    sim.set_wall_motion(1, velocity=(0.0, 0.0, 0.0))
    yield from run_chunks(sim, max(0, n_total - n1 - n2), chunk)


def s2(n: int, seed: int, rolling: str, workdir: Path, total: float = 4.0, parallel: bool | None = None,
       skin: float = 0.004) -> dict:
    """The cylinder-lift repose scene from the shared initial packing; returns timings and the final pile."""
    sim, meta, setup = s2_simulation(n, seed, rolling, workdir, parallel, skin)
    t0 = time.perf_counter()
    sim.run(1)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in s2_schedule(sim, meta, total):
        pass
    stepping = time.perf_counter() - t0
    steps = sim.step - 1
    return {"n": n, "seed": seed, "steps": sim.step, "setup_s": setup, "first_call_s": first, "stepping_s": stepping,
            "per_sphere_step_s": stepping / (steps * n), "final": np.column_stack([sim.a["sx"], sim.a["sr"]]),
            "ke_translational_J": sim.energy()["kinetic_translational"]}


def repose_angle(final: np.ndarray | Path, workdir: Path) -> float:
    """The shared analysis script's angle of a final pile: gingercal's (x, y, z, r) array or a LIGGGHTS dump."""
    if isinstance(final, Path):
        f, fmt = final, "liggghts"
    else:
        f, fmt = workdir / "final.xyzr", "xyzr"
        np.savetxt(f, final)
    out = workdir / "angle.json"
    subprocess.run([sys.executable, str(PEERS / "analysis" / "repose_angle.py"), str(f), "--format", fmt, "--json",
                    str(out)], check=True, capture_output=True)
    return float(json.loads(out.read_text())["angle_deg"])


# -- S3 -----------------------------------------------------------------------------------------


def clump10() -> ClumpTemplate:
    """The shared 10-sphere template; mass and inertia of the union by seeded Monte Carlo (2e5 points)."""
    d = np.loadtxt(PEERS / "common" / "clump10.txt")
    c, r = d[:, :3], d[:, 3]
    rng = np.random.default_rng(0)
    lo, hi = (c - r[:, None]).min(0), (c + r[:, None]).max(0)
    pts = rng.uniform(lo, hi, (200_000, 3))
    inside = np.any(np.linalg.norm(pts[:, None, :] - c[None], axis=-1) < r[None], axis=1)
    vol = float(np.prod(hi - lo) * inside.mean())
    p = pts[inside]
    com = p.mean(0)
    q = p - com
    m = P.RHO_P * vol
    tensor = m * (np.eye(3) * np.mean(np.sum(q * q, 1)) - (q.T @ q) / q.shape[0])
    w, vec = np.linalg.eigh(tensor)
    return ClumpTemplate((c - com) @ vec, r, m, w)


def s3_simulation(rolling: str, n: int = 500, seed: int = 32452867, parallel: bool | None = None,
                  skin: float = 0.004) -> Simulation:
    """The S3 set-up: ``n`` clumps of the shared template at seeded random places and orientations."""
    tpl = clump10()
    ext = float(np.max(np.linalg.norm(tpl.centres, axis=1) + tpl.radii))
    rng = np.random.default_rng(seed)
    pos = []
    while len(pos) < n:
        rr = (0.12 - ext) * math.sqrt(rng.random())
        th = 2 * math.pi * rng.random()
        p = np.array([rr * math.cos(th), rr * math.sin(th), rng.uniform(0.05 + ext, 0.85 - ext)])
        if all(np.linalg.norm(p - q) > 2 * ext for q in pos):
            pos.append(p)
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1)[:, None]
    st = assemble([tpl], np.zeros(n, dtype=int), np.array(pos), quat)
    settings = EngineSettings(rolling_model=rolling, time_step=P.DT_FRACTION * P.rayleigh_dt(0.005), skin=skin,
                              max_impact_speed=4.0, parallel=parallel)
    walls = [Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), Cylinder((0.0, 0.0, 0.45), (0.0, 0.0, 1.0), P.CYL_D / 2, 0.9)]
    return Simulation(st, materials(), walls, settings)


def s3(rolling: str, total: float = 0.5, n: int = 500, seed: int = 32452867, parallel: bool | None = None,
       skin: float = 0.004) -> dict:
    sim = s3_simulation(rolling, n, seed, parallel, skin)
    sim.run(1)
    t0 = time.perf_counter()
    nsteps = int(math.ceil(total / sim.dt))
    sim.run(nsteps)
    stepping = time.perf_counter() - t0
    return {"spheres": int(sim.a["sr"].shape[0]), "steps": nsteps, "stepping_s": stepping,
            "per_sphere_step_s": stepping / (nsteps * sim.a["sr"].shape[0])}


def provenance_record(command: str, args: argparse.Namespace) -> dict:
    """The provenance block of a benchmark's JSON: gingercal's version, the shared scene files it read (hashed),
    the options."""
    from gingercal.io.provenance import provenance

    files = {f"peers/{f}": PEERS / f for f in ("common/params.py", "common/gen_init.py", "common/clump10.txt",
                                                "liggghts/s2_repose.in", "liggghts/s3_clumps.in")
             if (PEERS / f).exists()}
    return provenance(command, files, {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()})


#: a LIGGGHTS deck's ``neighbor SKIN bin`` line, SKIN in group 1
NEIGHBOR_LINE = re.compile(r"^neighbor\s+(\S+)\s+bin", flags=re.M)


def deck_skin(deck: str) -> float:
    """The Verlet skin (m) of a LIGGGHTS deck of shared/peers/liggghts: its ``neighbor SKIN bin`` line."""
    m = NEIGHBOR_LINE.search((PEERS / "liggghts" / deck).read_text())
    return float(m.group(1)) if m else float("nan")


def liggghts_available() -> bool:
    return shutil.which("liggghts") is not None


def yade_available() -> bool:
    return shutil.which("yade") is not None


class PeerDecks:
    """The peers' decks, run from one copy of shared/peers under ``workdir`` (they write runs/ there)."""

    def __init__(self, workdir: Path) -> None:
        self.root = workdir / "peers"
        if not self.root.exists():
            shutil.copytree(PEERS, self.root)
            for f in self.root.rglob("*"):  # the shared copy is read-only
                f.chmod(0o755 if f.is_dir() or f.suffix == ".sh" else 0o644)
        self.count = 0

    def _init(self, n: int, seed: int = 12345) -> None:
        # the decks read runs/init_N: (re)made for the wanted seed of the shared generator
        init = self.root / "runs" / f"init_{n}"
        meta = init / "init.json"
        if not (init / "init.data").exists() or json.loads(meta.read_text()).get("seed") != seed:
            subprocess.run([sys.executable, str(self.root / "common" / "gen_init.py"), str(n), str(init), "--seed",
                            str(seed)], check=True, capture_output=True)

    def _run(self, n_init: int, name: str, script: str, args: list, seed: int = 12345) -> Path:
        """Run ``script ARGS RUNDIR`` on the packing of ``n_init`` spheres in a fresh runs/NAME_COUNT; its folder."""
        self._init(n_init, seed)
        self.count += 1
        run = self.root / "runs" / f"{name}_{self.count}"
        subprocess.run(["bash", str(self.root / script), *map(str, args), str(run)], check=True, capture_output=True,
                       cwd=self.root)
        return run


class Liggghts(PeerDecks):
    """LIGGGHTS 3.8 on the peers' decks (shared/peers/liggghts)."""

    @staticmethod
    def ranks(wanted: list[int]) -> list[int]:
        """The rank counts that can run here (``mpirun`` is needed above 1)."""
        return [k for k in wanted if k == 1 or shutil.which("mpirun") is not None]

    @staticmethod
    def _loops(run: Path) -> list[tuple[float, int, int]]:
        txt = (run / "screen.txt").read_text(errors="replace")
        if "ERROR" in txt:
            raise RuntimeError(f"LIGGGHTS failed in {run}: " + re.search(r"ERROR.*", txt).group(0))
        return [(float(a), int(b), int(c)) for a, b, c in
                re.findall(r"Loop time of ([\d.e+-]+) on \d+ procs for (\d+) steps with (\d+) atoms", txt)]

    def s2(self, n: int, ranks: int, total: float, seed: int = 12345) -> dict:
        """One S2 run (the shared packing of ``seed``); stepping time = sum of the loop times; the final dump."""
        run = self._run(n, f"h_s2_N{n}_np{ranks}", "liggghts/run_s2.sh", [n, ranks, total], seed)
        loops = self._loops(run)
        steps = sum(lp[1] for lp in loops)
        loop_s = sum(lp[0] for lp in loops)
        return {"n": n, "ranks": ranks, "steps": steps, "loop_s": loop_s, "per_sphere_step_s": loop_s / (n * steps),
                "final_dump": run / "final.dump"}

    def s3(self, ranks: int, total: float, skin: float | None = None) -> dict:
        """One S3 run; the timed run is the last loop (after the one-step insertion run), per sphere.

        ``skin``: the Verlet skin (m) written into the copied deck's ``neighbor`` line; None: the deck's own.
        """
        deck = self.root / "liggghts" / "s3_clumps.in"
        text = (PEERS / "liggghts" / "s3_clumps.in").read_text()
        if skin is not None:
            text, k = NEIGHBOR_LINE.subn(f"neighbor {skin:g} bin", text)
            if k != 1:
                raise RuntimeError(f"{deck}: no single 'neighbor SKIN bin' line to set the skin in")
        deck.write_text(text)
        # run_s3.sh takes the cylinder mesh from runs/init_2000
        run = self._run(2000, f"h_s3_np{ranks}", "liggghts/run_s3.sh", [ranks, total])
        loop_s, steps, nsph = self._loops(run)[-1]
        return {"ranks": ranks, "steps": steps, "spheres": nsph, "loop_s": loop_s,
                "per_sphere_step_s": loop_s / (nsph * steps)}


class Yade(PeerDecks):
    """Yade 2023.02a on the peers' decks (shared/peers/yade), ``-j THREADS``; stepping = wall time inside O.run."""

    def _log(self, run: Path) -> dict:
        p = run / "yade_log.json"
        if not p.exists():
            tail = (run / "screen.txt").read_text(errors="replace")[-400:] if (run / "screen.txt").exists() else ""
            raise RuntimeError(f"Yade wrote no yade_log.json in {run}: {tail}")
        return json.loads(p.read_text())

    def s2(self, n: int, threads: int, total: float) -> dict:
        """One S2 run (the shared packing; Yade's own elastic-plastic rolling spring, shared/spec/peers.md)."""
        run = self._run(n, f"y_s2_N{n}_j{threads}", "yade/run_s2.sh", [n, threads, total])
        lg = self._log(run)
        return {"n": n, "threads": threads, "steps": lg["steps"], "loop_s": lg["loop_wall_s"],
                "per_sphere_step_s": lg["loop_wall_s"] / (n * lg["steps"])}

    def s3(self, threads: int, total: float) -> dict:
        run = self._run(2000, f"y_s3_j{threads}", "yade/run_s3.sh", [threads, total])  # the mesh of init_2000
        lg = self._log(run)
        return {"threads": threads, "steps": lg["steps"], "spheres": lg["nspheres"], "loop_s": lg["loop_wall_s"],
                "per_sphere_step_s": lg["loop_wall_s"] / (lg["nspheres"] * lg["steps"])}


def _config(engine: str, k: int) -> str:
    if engine == "Yade":
        return f"Yade -j{k}"
    return "LIGGGHTS serial" if k == 1 else f"LIGGGHTS mpirun -np {k}"


def _bar_line(label: str, ours: list[float], peer: dict[int, list[float]], fraction: float = 0.5,
              engine: str = "LIGGGHTS") -> dict:
    """Print gingercal's median against ``fraction`` x the peer's fastest configuration's median."""
    g = statistics.median(ours)
    meds = {k: statistics.median(v) for k, v in peer.items() if v}
    for k, v in meds.items():
        print(f"{label}: {_config(engine, k)} median {v:.3e} s/sphere-step over {len(peer[k])} runs; "
              f"gingercal / {engine} = {g / v:.2f}")
    if not meds:
        return {}
    best = min(meds, key=meds.get)
    bar = fraction * meds[best]
    verdict = "meets" if g <= bar else "misses"
    print(f"{label}: bar = {fraction} x {_config(engine, best)} = {bar:.3e}; gingercal "
          f"median {g:.3e} = {g / bar:.2f} x the bar ({verdict} it)")
    return {f"{engine.lower()}_median_s": {str(k): v for k, v in meds.items()}, "bar_s": bar, "ratio_to_bar": g / bar}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["s1", "s2", "s3"])
    ap.add_argument("--n", type=int, nargs="+", default=[2000, 8000])
    ap.add_argument("--seeds", type=int, default=1, help="S2 seeds for the angle (the bar uses 5)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rolling", default="cdt_liggghts", help="rolling model (LIGGGHTS' variant to compare like with like)")
    ap.add_argument("--total", type=float, default=4.0, help="S2 simulated time, s")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--no-peer", action="store_true", help="do not run LIGGGHTS even when it is installed")
    ap.add_argument("--peer-np", type=int, nargs="+", default=[1, 2], help="LIGGGHTS rank counts (mpirun above 1)")
    ap.add_argument("--s3-total", type=float, default=0.5, help="S3 simulated time, s")
    ap.add_argument("--s2-skin", type=float, default=0.004, help="gingercal's Verlet skin on S2, m (the deck's 4 mm)")
    ap.add_argument("--s3-skin", type=float, default=0.004,
                    help="the Verlet skin on S3, m, for gingercal and (unless --peer-s3-skin) LIGGGHTS: default 4 mm, "
                         "gingercal's fastest; the LIGGGHTS deck has 2 mm (docs/engine.md, session 20)")
    ap.add_argument("--peer-s3-skin", type=float, default=None,
                    help="LIGGGHTS' skin on S3, m, written into its copied deck (default: --s3-skin)")
    ap.add_argument("--parallel", choices=["auto", "on", "off"], default="auto",
                    help="gingercal's kernels: by size (auto: parallel from 1000 spheres), always or never parallel")
    ap.add_argument("--no-yade", action="store_true", help="do not run Yade even when it is installed")
    ap.add_argument("--yade-threads", type=int, nargs="+", default=[2], help="Yade -j values (the bar: -j2)")
    ap.add_argument("--yade-max-n", type=int, default=2000,
                    help="run Yade on S2 up to this N (its bar is on N = 2000; one 4 s run there takes ~75 s)")
    args = ap.parse_args(argv)
    if args.peer_s3_skin is None:
        args.peer_s3_skin = args.s3_skin
    if min(args.s2_skin, args.s3_skin, args.peer_s3_skin) <= 0:
        ap.error("the skins (--s2-skin, --s3-skin, --peer-s3-skin) must be positive, in metres")
    yade = yade_available() and not args.no_yade
    print(f"Yade found ({shutil.which('yade')}): its decks run alternated too, -j {args.yade_threads}" if yade else
          "Yade runs skipped (--no-yade)" if args.no_yade else
          "Yade is NOT installed here (`apt-get install yade`): no Yade ratio is measured; the peers' figure on "
          "this machine was S2 N=2000 -j2 2.0e-6, S3 -j2 5.7e-7 s/sphere-step (shared/spec/peers.md)")
    yade_threads = args.yade_threads if yade else []
    par = {"auto": None, "on": True, "off": False}[args.parallel]
    peer = liggghts_available() and not args.no_peer
    if peer:
        ranks = Liggghts.ranks(args.peer_np)
        print(f"LIGGGHTS found ({shutil.which('liggghts')}): its decks run alternated with gingercal's, ranks {ranks}"
              + ("" if ranks == args.peer_np else " (mpirun not found: serial only)"))
    else:
        ranks = []
        print(("LIGGGHTS runs skipped (--no-peer)" if args.no_peer else
               "LIGGGHTS is NOT installed here (`apt-get install liggghts`): gingercal runs alone, "
               "no ratio is measured")
              + ". Reference figures measured by the peers on this machine (idle): S2 N=2000 LIGGGHTS -np 2 2.3e-7, "
              "serial 3.4e-7 s/sphere-step; N=8000 -np 2 2.8e-7; S3 Yade -j2 5.7e-7 (shared/spec/peers.md).")
    import numba

    res: dict = {"rolling_model": args.rolling, "parallel": args.parallel, "numba_threads": numba.get_num_threads(),
                 "skin_m": {"s2": args.s2_skin, "s3": args.s3_skin, "liggghts_s2": deck_skin("s2_repose.in"),
                            "liggghts_s3": args.peer_s3_skin}}
    print(f"Verlet skins: gingercal S2 {args.s2_skin * 1e3:g} mm, S3 {args.s3_skin * 1e3:g} mm; LIGGGHTS S2 "
          f"{res['skin_m']['liggghts_s2'] * 1e3:g} mm (its deck), S3 {args.peer_s3_skin * 1e3:g} mm (its "
          f"deck: {deck_skin('s3_clumps.in') * 1e3:g} mm)")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        lg = Liggghts(work) if peer else None
        ya = Yade(work) if yade else None
        if "s1" in args.scenes:
            r = s1(args.rolling)
            res["s1"] = r
            print(f"S1: rebound height {r['s1_rebound_height_m'] * 1e3:.2f} mm, apparent e {r['s1_apparent_e']:.4f} "
                  f"(peers 0.4355), contact {r['s1_contact_time_s'] * 1e3:.3f} ms (LIGGGHTS 1.91); gravity off: "
                  f"e {r['gravity_off_e']:.4f} for input {P.E_PW}", flush=True)
        if "s2" in args.scenes:
            res["s2"] = []
            for n in args.n:
                times, angles, peer_angles = [], [], []
                peer_times: dict[int, list[float]] = {nr: [] for nr in ranks}
                yade_times: dict[int, list[float]] = {nt: [] for nt in yade_threads} if n <= args.yade_max_n else {}
                for k in range(max(args.repeats, args.seeds) if n == args.n[0] else args.repeats):
                    seed = 12345 + (k if k < args.seeds else 0)
                    r = s2(n, seed, args.rolling, work, args.total, par, args.s2_skin)
                    times.append(r["per_sphere_step_s"])
                    if k < args.seeds and n <= 2000:
                        angles.append(repose_angle(r["final"], work))
                    print(f"S2 N={n} seed {seed}: {r['per_sphere_step_s']:.3e} s/sphere-step ({r['steps']} steps, "
                          f"stepping {r['stepping_s']:.1f} s, first call {r['first_call_s']:.2f} s)"
                          + (f", angle {angles[-1]:.1f} deg" if k < len(angles) else ""), flush=True)
                    # the timing runs (k < repeats) on the timed seed; the angle runs (k < seeds) on gingercal's seed
                    for nr in ranks if k < args.repeats else []:
                        p = lg.s2(n, nr, args.total)
                        peer_times[nr].append(p["per_sphere_step_s"])
                        print(f"S2 N={n} LIGGGHTS {'serial' if nr == 1 else f'-np {nr}'}: "
                              f"{p['per_sphere_step_s']:.3e} s/sphere-step ({p['steps']} steps, "
                              f"loop {p['loop_s']:.1f} s)",
                              flush=True)
                    if lg is not None and args.seeds > 1 and k < args.seeds and n <= 2000:
                        p = lg.s2(n, 1, args.total, seed)
                        peer_angles.append(repose_angle(p["final_dump"], work))
                        print(f"S2 N={n} seed {seed} LIGGGHTS serial: angle {peer_angles[-1]:.1f} deg", flush=True)
                    for nt in yade_times if k < args.repeats else []:
                        p = ya.s2(n, nt, args.total)
                        yade_times[nt].append(p["per_sphere_step_s"])
                        print(f"S2 N={n} Yade -j{nt}: {p['per_sphere_step_s']:.3e} s/sphere-step ({p['steps']} steps, "
                              f"stepping {p['loop_s']:.1f} s)", flush=True)
                row = {"n": n, "median_per_sphere_step_s": statistics.median(times), "runs": times, "angles_deg": angles}
                if len(angles) > 1:
                    row["angle_mean_deg"] = statistics.mean(angles)
                    row["angle_sem_deg"] = statistics.stdev(angles) / math.sqrt(len(angles))
                if len(angles) > 1 and len(peer_angles) > 1:
                    # the same-physics bar: the means over the seeds agree within two standard errors of the difference
                    pm, ps = statistics.mean(peer_angles), statistics.stdev(peer_angles) / math.sqrt(len(peer_angles))
                    diff, se = row["angle_mean_deg"] - pm, math.hypot(row["angle_sem_deg"], ps)
                    row.update(liggghts_angles_deg=peer_angles, liggghts_angle_mean_deg=pm, liggghts_angle_sem_deg=ps,
                               angle_difference_deg=diff, angle_difference_se_deg=se, angles_agree=abs(diff) <= 2 * se)
                    print(f"S2 N={n} angle over {len(angles)} seeds: gingercal {row['angle_mean_deg']:.2f} ± "
                          f"{row['angle_sem_deg']:.2f} deg, LIGGGHTS {pm:.2f} ± {ps:.2f} deg; difference {diff:+.2f} ± "
                          f"{se:.2f} deg: {'within' if abs(diff) <= 2 * se else 'outside'} two standard errors",
                          flush=True)
                res["s2"].append(row)
                print(f"S2 N={n}: median {row['median_per_sphere_step_s']:.3e} s/sphere-step over {len(times)} runs")
                if ranks:
                    row["peer"] = _bar_line(f"S2 N={n}", times, peer_times)
                    row["liggghts_runs"] = {str(k): v for k, v in peer_times.items()}
                if yade_times:
                    row["yade"] = _bar_line(f"S2 N={n}", times, yade_times, 0.1, "Yade")
                    row["yade_runs"] = {str(k): v for k, v in yade_times.items()}
        if "s3" in args.scenes:
            times = []
            peer_times = {nr: [] for nr in ranks}
            yade_times = {nt: [] for nt in yade_threads}
            for _ in range(args.repeats):
                times.append(s3(args.rolling, args.s3_total, parallel=par, skin=args.s3_skin)["per_sphere_step_s"])
                print(f"S3 gingercal: {times[-1]:.3e} s/sphere-step", flush=True)
                for nr in ranks:
                    p = lg.s3(nr, args.s3_total, args.peer_s3_skin)
                    peer_times[nr].append(p["per_sphere_step_s"])
                    print(f"S3 LIGGGHTS {'serial' if nr == 1 else f'-np {nr}'}: {p['per_sphere_step_s']:.3e} "
                          f"s/sphere-step ({p['spheres']} spheres, {p['steps']} steps)", flush=True)
                for nt in yade_threads:
                    p = ya.s3(nt, args.s3_total)
                    yade_times[nt].append(p["per_sphere_step_s"])
                    print(f"S3 Yade -j{nt}: {p['per_sphere_step_s']:.3e} s/sphere-step ({p['spheres']} spheres, "
                          f"{p['steps']} steps)", flush=True)
            res["s3"] = {"median_per_sphere_step_s": statistics.median(times), "runs": times}
            print(f"S3 500 clumps x 10: median {statistics.median(times):.3e} s/sphere-step over {len(times)} runs")
            # the S3 bar is the stricter of half of LIGGGHTS' faster configuration and a tenth of Yade's
            if ranks:
                res["s3"]["peer"] = _bar_line("S3", times, peer_times)
                res["s3"]["liggghts_runs"] = {str(k): v for k, v in peer_times.items()}
            if yade_threads:
                res["s3"]["yade"] = _bar_line("S3", times, yade_times, 0.1, "Yade")
                res["s3"]["yade_runs"] = {str(k): v for k, v in yade_times.items()}
    if args.json:
        res["provenance"] = provenance_record("benchmarks/peers.py", args)
        args.json.write_text(json.dumps(res, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
