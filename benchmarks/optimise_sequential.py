"""Simulations to reach a target: steepest ascent + Box–Behnken + fit + solve + validate (method.md's route)
against the GP sequential design (``optimise search --method gp``), on the same scene, target and tolerance.

Scene: the reduced repose scene of ``optimise run``'s tests and of the 17-run Box–Behnken check in
docs/optimise.md — a 70 mm cylinder, 100 spheres of 5 mm, 480 × 360 px render, fill ≤ 1 s, pile ≤ 1.5 s
(1–3 s a run here). Response: the **pile height** (m), not the image angle: on a pile of 100 spheres the angle
is noise-dominated — 3 replicates at each of 5 settings of the box (its centre, both path ends, two edge
midpoints) measured here: image angle pooled replicate SD 8.8° against means spanning 28–40°; pile height
pooled SD 2.1 mm against means spanning 34–51 mm — so with the angle both methods would only chase noise.
Default tolerance 2.5 mm, about the standard error of a 3-replicate mean (the GP's fitted noise SD was
3.2 mm on one search). ``--scene ginger --clump C.json`` runs docs/optimise.md's end-to-end scene instead
(60 pieces of a 20-sphere ginger clump in a 160 mm cylinder, ≈ 45 s a run here) with the image angle,
target 28.6°, tol 2.5°: one seed takes ≈ 20 min, and its angle scatters by ≈ 10° between replicates.

Factors: e1, f3, f4 (particle–particle restitution, sliding and rolling friction) over method.md's
steepest-ascent box e1 0.15–0.65, f3 0.37–0.87, f4 0.32–0.82.

(a) **SA + BBD**: the 6-step path over that box; the step nearest the target centres a 17-run Box–Behnken
    (neighbouring steps as ∓1; a best step at an end of the path is moved to the nearest interior step, and
    noted); quadratic fit; solve for T; the recommended point simulated with 3 replicates: 26 simulations.
(b) **GP**: ``sequential_search`` over the whole box, budget 26 (the same), batches of ``--workers`` points,
    3 replicates at the recommended point, stopping when its simulated mean and the GP's SD there are within tol.

Printed per seed and method: simulations used, wall time, |simulated mean − T| at the recommended point
(mm), whether that is within tol, and the parameter uncertainty each leaves (per-factor width of the set of
settings with P(|f − T| < tol) ≥ 0.5 under its surrogate, sampled with 4096 Sobol points of *its* box: the
RSM's is the Box–Behnken box, the GP's the whole path box; ``set %``: that set's volume as a percentage of the
whole path box — the RSM says nothing outside its own box, so its smaller set is unexplored, not excluded).

Run: ``nice -n 5 .venv/bin/python benchmarks/optimise_sequential.py [--seeds 3] [--workers 2]`` (≈ 3 min a seed
on 2 cores); ``--scene ginger --clump g01.clump.json --seeds 1`` for the ginger scene.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gingercal.doe import designs as D
from gingercal.doe.batch import RunSpec, finished_result, make_executor, run_batch, specs_from_design
from gingercal.doe.factors import Factor
from gingercal.doe.fit import fit_results
from gingercal.doe.scene_task import prepare_task
from gingercal.doe.sequential import consistent_set, sequential_search
from gingercal.doe.solve import Goal, solve

ROOT = Path(__file__).resolve().parents[1]
OPTS = {"cylinder_diameter": 0.07, "cylinder_height": 0.12, "count": 100, "image_width": 480, "image_height": 360,
        "fill_time_max": 1.0, "pile_time_max": 1.5}
#: ``--scene ginger``: docs/optimise.md's end-to-end check (60 pieces of a 20-sphere ginger clump, 160 mm cylinder)
OPTS_GINGER = {"cylinder_diameter": 0.16, "cylinder_height": 0.30, "count": 60, "strike_off": False,
               "insert_packing": 0.3, "image_width": 800, "image_height": 600, "fill_time_max": 4.0,
               "pile_time_max": 4.0}
#: scene -> (options, response, default target, default tol, unit scale for printing, unit)
SCENES = {"spheres": (OPTS, "pile_height", 0.042, 0.0025, 1000.0, "mm"),
          "ginger": (OPTS_GINGER, "angle_image_deg", 28.6, 2.5, 1.0, "deg")}
BOX = [Factor("e1", 0.15, 0.65), Factor("f3", 0.37, 0.87), Factor("f4", 0.32, 0.82)]
NAMES = [f.name for f in BOX]


def _sphere_clump(path: Path) -> Path:
    sys.path.insert(0, str(ROOT / "tests"))
    from helpers import sphere_clump

    return sphere_clump(path, R=0.005)


def _values(root: Path, specs) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for s in specs:
        d = finished_result(root / s.folder_name, s)
        v = d["result"].get("response") if d else None
        if v is not None:
            out.setdefault(s.run_id, []).append(float(v))
    return out


def route_sa_bbd(task, T: float, tol: float, seed: int, workers: int, out: Path) -> dict:
    """(a): path → Box–Behnken → quadratic fit → solve → validation with 3 replicates."""
    t0 = time.perf_counter()
    ex = make_executor(workers=workers)
    notes = []
    try:
        path = D.steepest_ascent(BOX, 6)
        ps = specs_from_design(path, 1, seed)
        run_batch(task, ps, out / "path", executor=ex)
        pv = _values(out / "path", ps)
        y = np.array([np.mean(pv[s.run_id]) if s.run_id in pv else np.nan for s in ps])
        err = np.abs(y - T)
        err = np.where(np.isfinite(err), err, np.inf)
        best = int(np.argmin(err))
        if best in (0, len(y) - 1):
            notes.append(f"path best step {best + 1} is an end; moved to the nearest interior step")
            best = min(max(best, 1), len(y) - 2)
        lo, hi = path.actual[best - 1], path.actual[best + 1]
        bfac = [Factor(n, float(min(a, b)), float(max(a, b))) for n, a, b in zip(NAMES, lo, hi)]
        bbd = D.box_behnken(bfac, centre_points=5, seed=seed)
        bs = specs_from_design(bbd, 1, seed)
        run_batch(task, bs, out / "bbd", executor=ex)
        bv = _values(out / "bbd", bs)
        csvp = out / "bbd.csv"
        with open(csvp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([*NAMES, "y"])
            for s in bs:
                if s.run_id in bv:
                    w.writerow([*(repr(s.params[n]) for n in NAMES), repr(bv[s.run_id][0])])
        n_missing = len(bs) - len(bv)
        if n_missing:
            notes.append(f"{n_missing} BBD run(s) without a response")
        fit = fit_results(csvp, NAMES, "y", model="quadratic", levels={f.name: (f.low, f.high) for f in bfac})
        sv = solve(fit, Goal("target", T), starts=32, seed=seed)
        rec = sv["solution"]["factors"]
        vs = [RunSpec("v01", dict(rec), seed=seed + 1000 * r + 500 + 1, replicate=r) for r in (1, 2, 3)]
        run_batch(task, vs, out / "validate", executor=ex)
        vv = _values(out / "validate", vs).get("v01", [])
    finally:
        ex.close()
    m = fit.model("full")
    unc = consistent_set(lambda x: (m.predict(x), m.prediction_se(x)), bfac, T, tol, seed=seed)
    mean = float(np.mean(vv)) if vv else float("nan")
    # the consistent set's volume as a fraction of the whole path box (the RSM knows only its own box)
    vol = unc["fraction"] * float(np.prod([(f.high - f.low) / (g.high - g.low) for f, g in zip(bfac, BOX)]))
    return {"sims": len(ps) + len(bs) + len(vs), "wall": time.perf_counter() - t0, "mean": mean,
            "err": abs(mean - T), "reached": bool(abs(mean - T) <= tol), "rec": rec, "unc": unc, "vol": vol,
            "feasible": sv["feasible"], "notes": notes, "n": len(vv)}


def route_gp(task, T: float, tol: float, seed: int, workers: int, budget: int, out: Path) -> dict:
    """(b): the GP sequential design over the whole path box."""
    t0 = time.perf_counter()
    r = sequential_search(task, BOX, T, out, budget=budget, tol=tol, batch_size=workers, replicates=3, seed=seed,
                          workers=workers)
    rec = r.recommended
    return {"sims": r.n_simulations, "wall": time.perf_counter() - t0, "mean": rec["mean"],
            "err": abs(rec["mean"] - T), "reached": r.converged, "rec": rec["factors"], "unc": r.uncertainty,
            "vol": r.uncertainty["fraction"],
            "status": r.status, "notes": [], "n": rec["n"], "plot": r.plot_path}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--scene", choices=sorted(SCENES), default="spheres",
                    help="spheres: the reduced 100-sphere repose, pile height (default); ginger: 60 ginger clumps "
                         "(--clump), the image angle")
    ap.add_argument("--clump", type=Path, default=None, help="the clump for --scene ginger (gingercal fill ...)")
    ap.add_argument("--target", type=float, default=None, help="default: 0.042 m (spheres), 28.6 deg (ginger)")
    ap.add_argument("--tol", type=float, default=None,
                    help="default ≈ the SE of a 3-replicate mean: 0.0025 m (spheres), 2.5 deg (ginger)")
    ap.add_argument("--budget", type=int, default=26, help="GP budget (SA + BBD + validation uses 6 + 17 + 3)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="keep the run folders here (default: a temp folder)")
    a = ap.parse_args()
    tmp = tempfile.TemporaryDirectory() if a.out is None else None
    out = Path(tmp.name) if tmp else a.out
    out.mkdir(parents=True, exist_ok=True)
    mats = out / "materials.toml"
    if not mats.exists():
        subprocess.run([str(ROOT / ".venv" / "bin" / "gingercal"), "materials", "init", str(mats)], check=True,
                       capture_output=True)
    opts, response, t_def, tol_def, scale, unit = SCENES[a.scene]
    a.target = t_def if a.target is None else a.target
    a.tol = tol_def if a.tol is None else a.tol
    if a.scene == "ginger":
        if a.clump is None:
            ap.error("--scene ginger needs --clump (e.g. gingercal fill samples/meshes/ginger_01.stl --max-spheres 20 "
                     "--min-radius-mm 3 --density 1094.7 -o g01.clump.json)")
        clump = a.clump.resolve()
        what = f"repose of 60 pieces of {clump.name} (160 mm cylinder), response image angle (both flanks)"
    else:
        clump = _sphere_clump(out / "sphere5mm.clump.json")
        what = "reduced repose (100 spheres of 5 mm, 70 mm cylinder), response pile height"
    task, *_ = prepare_task(NAMES, mats, "repose", clump, None, None, "pooled", None, opts)
    task = dataclasses.replace(task, response=response)
    print(f"scene: {what}; target {scale * a.target:g} {unit}, tol {scale * a.tol:g} {unit}; workers {a.workers}; "
          "box e1 0.15-0.65, f3 0.37-0.87, f4 0.32-0.82")
    hdr = (f"{'seed':>4s} {'method':8s} {'sims':>4s} {'wall s':>7s} {'|err| ' + unit:>8s} {'reached':>7s} "
           f"{'rec e1':>6s} {'rec f3':>6s} {'rec f4':>6s} {'set %':>6s}  consistent-set width e1 / f3 / f4 "
           "(weighted 95 %)")
    print(hdr, flush=True)
    rows = []
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        for name, fn in (("SA+BBD", lambda s=seed: route_sa_bbd(task, a.target, a.tol, s, a.workers,
                                                                   out / f"sa_bbd_{s}")),
                         ("GP", lambda s=seed: route_gp(task, a.target, a.tol, s, a.workers, a.budget,
                                                        out / f"gp_{s}"))):
            r = fn()
            rows.append((name, r))
            w = " / ".join("—" if v["consistent_width"] is None else f"{v['consistent_width']:.3f}"
                           for v in r["unc"]["factors"].values())
            ww = " / ".join("—" if v["weighted_ci95_width"] is None else f"{v['weighted_ci95_width']:.3f}"
                            for v in r["unc"]["factors"].values())
            print(f"{seed:4d} {name:8s} {r['sims']:4d} {r['wall']:7.1f} {scale * r['err']:8.2f} "
                  f"{'yes' if r['reached'] else 'no':>7s} {r['rec']['e1']:6.3f} {r['rec']['f3']:6.3f} "
                  f"{r['rec']['f4']:6.3f} {100 * r['vol']:6.2f}  {w} ({ww})"
                  + (f"  [{'; '.join(r['notes'])}]" if r["notes"] else "")
                  + (f"  [{r['status']}]" if "status" in r else ""), flush=True)
    for name in ("SA+BBD", "GP"):
        rs = [r for n, r in rows if n == name]
        print(f"mean {name:8s} sims {np.mean([r['sims'] for r in rs]):5.1f}  wall {np.mean([r['wall'] for r in rs]):6.1f} s"
              f"  |err| {scale * np.mean([r['err'] for r in rs]):5.2f} {unit}  reached {sum(r['reached'] for r in rs)}/{len(rs)}")
    if tmp:
        tmp.cleanup()


if __name__ == "__main__":
    main()
