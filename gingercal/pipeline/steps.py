"""The steps of ``gingercal pipeline``: what each reads, which settings key it, and what it writes.

Every step is a :class:`Step`: ``inputs(ctx)`` names the files it reads (their
content hashes key it), ``settings(ctx)`` the options that change its result,
and ``run(ctx, folder)`` does the work through the library functions of the
commands (``fill``, ``calibrate``, ``repose-image``, ``optimise``,
``diagnose``) and returns the files it wrote and a small JSON summary, which
the report and the downstream steps read.  The order of :data:`STEPS` is the
lab's chain; docs/pipeline.md lists what each step writes.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from gingercal.errors import ConvergenceError, InputError
from gingercal.io.materials import Update, Value, apply_updates, default_materials, dumps_materials, read_materials
from gingercal.io.provenance import sha256_file, utc_now
from gingercal._version import __version__
from gingercal.io.atomic import atomic_write_text, write_json
from gingercal.pipeline.cache import StepRecord
from gingercal.pipeline.manifest import RANGE_TESTS, Manifest

RESPONSE = "theta_deg"
#: bench tests whose values are DEM inputs of the particle-steel simulations (the rest bound the design)
STEEL_TESTS = ("compression", "restitution", "sliding", "rolling")


@dataclass
class Context:
    """What the steps share: the manifest, the output folder, where batches run, and the finished records."""

    manifest: Manifest
    out: Path
    workers: int | None = None
    scheduler: str | None = None
    cluster: str | None = None
    records: dict[str, StepRecord] = field(default_factory=dict)
    on_batch: Callable[[str, str, str, int, int], None] | None = None  # (step, run, status, done, total)

    def file(self, step: str, name: str) -> Path:
        return self.records[step].path(self.out, name)

    def result(self, step: str) -> dict:
        return self.records[step].result

    def batch(self) -> dict[str, Any]:
        m = self.manifest
        workers = self.workers if self.workers is not None else m.run.workers
        if self.scheduler or self.cluster:
            workers = None
        return {"workers": workers, "scheduler": self.scheduler, "cluster": self.cluster, "retries": m.run.retries}

    def progress(self, step: str) -> Callable[[str, str, int, int], None] | None:
        if self.on_batch is None:
            return None
        cb = self.on_batch
        return lambda run, status, done, total: cb(step, run, status, done, total)


@dataclass(frozen=True)
class Step:
    """One step: ``name`` (``--from``/``--until`` take it, or its ``group``), its folder and its section."""

    name: str
    folder: str
    section: str
    enabled: Callable[[Manifest], bool]
    inputs: Callable[[Context], dict[str, Any]]
    settings: Callable[[Context], dict[str, Any]]
    run: Callable[[Context, Path], tuple[dict[str, Path], dict[str, Any]]]
    group: str = ""

    @property
    def cli_name(self) -> str:
        return self.group or self.name


# -- shared inputs ----------------------------------------------------------------------------------------


def _sim_materials(ctx: Context) -> Path:
    """The materials the simulations run with: after the inverse calibrations when there are any."""
    return ctx.file("check", "materials") if "check" in ctx.records else ctx.file("materials", "materials")


def _sim_inputs(ctx: Context) -> dict[str, Any]:
    m = ctx.manifest
    d: dict[str, Any] = {"materials": _sim_materials(ctx), "clump": ctx.file("fill", "clump")}
    if m.scene is not None and m.scene.scene_file is not None:
        d["scene_file"] = m.scene.scene_file
    return d


def _scene_settings(ctx: Context) -> dict[str, Any]:
    s = ctx.manifest.scene
    return {"options": dict(s.options), "flank": s.flank, "measure": s.measure, "seed": ctx.manifest.seed}


def _target(ctx: Context) -> float:
    """The angle the design solves for: the photos' pooled mean, or ``[fit] target``."""
    fit = ctx.manifest.fit
    t = fit.target if fit is not None else "photos"
    if t != "photos":
        return float(t)
    if "repose-image" not in ctx.records:
        raise InputError("the target angle comes from the photos, but step repose-image has not run "
                         "(add [repose_image] or give [fit] target = ANGLE_DEG)")
    mean = ctx.result("repose-image")["pooled"]["mean_deg"]
    if mean is None:
        raise InputError("no pile photo could be measured, so there is no target angle; see "
                         "repose-image/repose.json or give [fit] target = ANGLE_DEG")
    return float(mean)


def _target_inputs(ctx: Context) -> dict[str, Any]:
    fit = ctx.manifest.fit
    if (fit is None or fit.target == "photos") and "repose-image" in ctx.records:
        return {"photos_result": ctx.file("repose-image", "json")}
    return {}


def _calibrate(step_test: str, ctx: Context):
    from gingercal.bench.calibrate import calibrate_bench

    b = ctx.manifest.bench_step(step_test)
    return calibrate_bench(b.test, b.csv, b.options, drop_bad_rows=b.drop_bad_rows)


def _base_materials(ctx: Context):
    m = ctx.manifest
    return read_materials(m.materials_base) if m.materials_base else default_materials(command="pipeline")


def _base_input(ctx: Context) -> dict[str, Any]:
    return {"materials_base": ctx.manifest.materials_base} if ctx.manifest.materials_base else {}


def _bench_settings(ctx: Context, tests) -> dict[str, Any]:
    return {t: {"options": b.options, "drop_bad_rows": b.drop_bad_rows}
            for t in tests if (b := ctx.manifest.bench_step(t)) is not None}


# -- fill -------------------------------------------------------------------------------------------------


def _fill_density(ctx: Context) -> float:
    return float(_base_materials(ctx).particle.density.value)


def _fill_run(ctx: Context, d: Path):
    from gingercal.shape.fill import FillOptions
    from gingercal.shape.fill_run import fill_run

    f = ctx.manifest.fill
    clump, preview = d / "clump.json", d / "clump.png"
    run = fill_run(f.mesh, clump, FillOptions(**f.options), density=_fill_density(ctx), units=f.units,
                   preview=preview)
    if run.failures:
        raise InputError(f"fill {f.mesh}: {run.failures[0]}")
    doc = run.to_json()
    write_json(d / "fill.json", doc)
    c = doc["clumps"][0]
    met = c["metrics"]
    keys = ("volume_error_pct", "union_outside_mesh_pct", "symmetric_mean_deviation", "hausdorff",
            "inertia_error_max_pct", "com_offset", "bumpiness_rms")
    fidelity = {k: ({"value": met[k]["value"], "ci95": met[k].get("ci95")} if isinstance(met[k], dict)
                    else {"value": met[k], "ci95": None}) for k in keys if k in met}
    return ({"clump": clump, "preview": preview, "json": d / "fill.json"},
            {"mesh": f.mesh.name, "spheres": c["spheres"],
             "method": c["method"]["name"] if isinstance(c["method"], dict) else c["method"], "mass_kg": c["mass"],
             "dimensions_m": c["dimensions"], "density": run.density, "density_source": run.density_source,
             "metrics": fidelity})


# -- bench ------------------------------------------------------------------------------------------------


def _bench_step(test: str) -> Step:
    def run(ctx: Context, d: Path):
        r = _calibrate(test, ctx)
        p = d / "calibration.json"
        write_json(p, r.to_json())
        return ({"json": p}, {
            "test": test, "title": r.test.title, "csv": ctx.manifest.bench_step(test).csv.name,
            "parameters": {k: {"value": e.value, "ci95": list(e.ci95), "n": e.n, "unit": e.unit, "sd": e.sd,
                               "min": e.min, "max": e.max} for k, e in r.parameters.items()},
            "written": dict(r.targets), "notes": list(r.notes), "checks": list(r.checks),
            "rows_dropped": len(r.dropped)})

    return Step(f"bench.{test}", f"calibration/{test}", f"bench.{test}",
                lambda m: m.bench_step(test) is not None,
                lambda ctx: {"csv": ctx.manifest.bench_step(test).csv},
                lambda ctx: _bench_settings(ctx, [test])[test], run, group="bench")


# -- materials (what the simulations start from) ------------------------------------------------------------


def _apply_bench(ctx: Context, m, tests, created: str):
    changes: list[str] = []
    for t in tests:
        if ctx.manifest.bench_step(t) is None:
            continue
        m, ch = apply_updates(m, _calibrate(t, ctx).updates(created))
        changes += ch
    return m, changes


def _created(ctx: Context, tests) -> str:
    """A stable time for values computed from these inputs: the newest finish of their bench steps."""
    times = [ctx.records[f"bench.{t}"].finished for t in tests if f"bench.{t}" in ctx.records]
    return max(times) if times else utc_now()


def _materials_run(ctx: Context, d: Path):
    m, changes = _apply_bench(ctx, _base_materials(ctx), STEEL_TESTS, _created(ctx, STEEL_TESTS))
    p = d / "materials.toml"
    atomic_write_text(p, dumps_materials(m))
    return {"materials": p}, {"changes": changes, "tests": [t for t in STEEL_TESTS if ctx.manifest.bench_step(t)]}


# -- check: simulated bench tests and inverse calibrations ------------------------------------------------------


def _check_run(ctx: Context, d: Path):
    from gingercal.scenes.bench_sim import simulate_bench
    from gingercal.scenes.inverse import invert_bench

    c = ctx.manifest.check
    mats = d / "materials.toml"
    shutil.copyfile(ctx.file("materials", "materials"), mats)
    clump = ctx.file("fill", "clump")
    outputs: dict[str, Path] = {"materials": mats}
    result: dict[str, Any] = {"checks": {}, "inverse": {}}
    for t in c.tests:
        b = ctx.manifest.bench_step(t)
        s = simulate_bench(t, b.csv, clump, mats, repeats=c.repeats, seed=ctx.manifest.seed,
                           bench_options=b.options, scene_options=c.options.get(t), out=d / f"check_{t}")
        p = d / f"check_{t}.json"
        write_json(p, s.to_json())
        outputs[f"check_{t}"] = p
        result["checks"][t] = {"observable": s.observable, "unit": s.unit, "measured": s.measured,
                               "simulated": s.simulated, "simulated_ci95": list(s.simulated_ci95),
                               "observable_error": s.observable_error, "dem_input": dict(s.dem_input),
                               "measured_parameter": s.measured_parameter,
                               "apparent_parameter": s.apparent_parameter, "parameter_error": s.parameter_error}
    for t in c.inverse:
        b = ctx.manifest.bench_step(t)
        try:
            r = invert_bench(t, b.csv, clump, mats, repeats=c.repeats, seed=ctx.manifest.seed,
                             tolerance=c.tolerance, max_trials=c.max_trials, bench_options=b.options,
                             scene_options=c.options.get(t), out=d / f"inverse_{t}", update=mats)
        except ConvergenceError as exc:
            # a finding, not a failure: no DEM input reproduces the bench mean, so the bench value stays
            result["inverse"][t] = {"failed": str(exc).removeprefix("--inverse: "), "kept": "the bench value"}
            continue
        p = d / f"inverse_{t}.json"
        write_json(p, r.to_json())
        outputs[f"inverse_{t}"] = p
        result["inverse"][t] = {"property": r.prop, "value": r.value, "ci95": list(r.ci95),
                                "bench_value": r.bench_value, "target": r.target, "simulated": r.simulated,
                                "simulated_ci95": list(r.simulated_ci95), "matched": r.matched,
                                "trials": len(r.trials), "observable": r.observable, "unit": r.unit}
    return outputs, result


def _check_inputs(ctx: Context) -> dict[str, Any]:
    c = ctx.manifest.check
    return {"materials": ctx.file("materials", "materials"), "clump": ctx.file("fill", "clump"),
            **{f"csv_{t}": ctx.manifest.bench_step(t).csv for t in c.tests}}


def _check_settings(ctx: Context) -> dict[str, Any]:
    c = ctx.manifest.check
    return {**dataclasses.asdict(c), "bench": _bench_settings(ctx, c.tests), "seed": ctx.manifest.seed}


# -- repose-image -------------------------------------------------------------------------------------------


def _repose_run(ctx: Context, d: Path):
    from gingercal.imaging.options import MeasureOptions
    from gingercal.imaging.run import repose_image

    s = ctx.manifest.repose_image
    batch = repose_image(list(s.photos), MeasureOptions(**s.options), json_path=d / "repose.json",
                         csv_path=d / "repose.csv", overlay_dir=d / "overlays")
    if not batch.summary["n_ok"]:
        reasons = "; ".join(f"{r.path.name}: {r.error}" for r in batch.failed)
        raise InputError(f"no pile photo could be measured ({reasons})")
    outputs = {"json": d / "repose.json", "csv": d / "repose.csv"}
    overlays = sorted((d / "overlays").glob("*.png"))
    outputs.update({f"overlay_{i + 1}": p for i, p in enumerate(overlays)})
    return outputs, {**batch.summary, "photos": [p.name for p in s.photos],
                     "failed": [r.path.name for r in batch.failed]}


# -- design steps -------------------------------------------------------------------------------------------


def _factor_ranges(ctx: Context, section: str = "ascent") -> dict[str, tuple[float, float]]:
    out = {}
    for name, v in getattr(ctx.manifest, section).factors.items():
        if isinstance(v, str):
            p = ctx.result(f"bench.{v}")["parameters"][RANGE_TESTS[v]]
            out[name] = (round(p["min"], 3), round(p["max"], 3))
        else:
            out[name] = tuple(v)
    return out


def _batch(ctx: Context, step: str, design: Path, d: Path, replicates: int):
    from gingercal.doe.scene_task import optimise_run

    s = ctx.manifest.scene
    r = optimise_run(design, d / "run", _sim_materials(ctx), scene="repose", clump=ctx.file("fill", "clump"),
                     replicates=replicates, seed=ctx.manifest.seed, flank=s.flank, measure=s.measure, response=RESPONSE,
                     scene_file=s.scene_file, options=s.options, progress=ctx.progress(step), **ctx.batch())
    if r.report.failed:
        raise InputError(f"{len(r.report.failed)} simulation(s) failed after their retries "
                         f"(see {d / 'run' / 'optimise_run.json'}); rerun to retry them")
    if r.missing:
        first = next(iter(r.missing.values()))
        raise InputError(f"{len(r.missing)} of {len(r.report.results) or len(r.missing)} run(s) gave no measurable "
                         f"pile ({first[:160]}); make the pile larger ([scene] count, cylinder_diameter) or add "
                         "replicates")
    return r


def _read_rows(results_csv: Path) -> list[dict]:
    import csv

    with open(results_csv, newline="", encoding="utf-8") as fh:
        lines = [ln for ln in fh if not ln.startswith("#")]
    return list(csv.DictReader(lines))


def _ascent_run(ctx: Context, d: Path):
    from gingercal.doe.commands import optimise_design
    from gingercal.doe.factors import make_factor

    a = ctx.manifest.ascent
    ranges = _factor_ranges(ctx)
    design = d / "design.csv"
    optimise_design("steepest-ascent", design, factors=[make_factor(n, lo, hi) for n, (lo, hi) in ranges.items()],
                    responses=[RESPONSE], seed=ctx.manifest.seed, steps=a.steps, force=True)
    r = _batch(ctx, "ascent", design, d, a.replicates)
    return ({"design": design, "results": r.design_out, "run": d / "run" / "optimise_run.json"},
            {"factors": {n: list(v) for n, v in ranges.items()}, "rows": _read_rows(r.design_out),
             "simulated": len(r.report.finished), "reused": len(r.report.skipped)})


def _ascent_settings(ctx: Context) -> dict[str, Any]:
    a = ctx.manifest.ascent
    return {"factors": {n: list(v) for n, v in _factor_ranges(ctx).items()}, "steps": a.steps,
            "replicates": a.replicates, **_scene_settings(ctx)}


def _ascent_inputs(ctx: Context) -> dict[str, Any]:
    # the bench JSONs only bound the factors; their values are in the settings already
    return _sim_inputs(ctx)


def _centre_step(rows: list[dict], target: float) -> tuple[int, int, str]:
    """The ascent step the Box-Behnken design is centred on: the smallest error, or its neighbour at an end.

    Returns ``(centre index, best index, note)``.  The lab's rule needs an interior best step; when the best
    is the first or last one, the design is centred on the step next to it, so that the box still reaches it
    (coded -1 or +1), and the note says so (extend the ascent ranges for a design centred on it).
    """
    y = [float(r[RESPONSE]) for r in rows]
    err = [abs(v - target) / abs(target) for v in y]
    best = min(range(len(y)), key=err.__getitem__)
    centre = min(max(best, 1), len(y) - 2)
    note = "" if centre == best else (
        f"the smallest error ({100 * err[best]:.2f} %) is at step {best + 1} of {len(y)}, an end of the path; the "
        f"design is centred on step {centre + 1} so that its box reaches step {best + 1} (extend the ascent ranges "
        "for a design centred on it)")
    return centre, best, note


def _bbd_run(ctx: Context, d: Path):
    from gingercal.doe.commands import optimise_design
    from gingercal.doe.factors import make_factor

    b = ctx.manifest.bbd
    target = _target(ctx)
    rows = ctx.result("ascent")["rows"]
    c, best, note = _centre_step(rows, target)
    factors = []
    for n in ctx.manifest.ascent.factors:
        lo, hi = sorted((float(rows[c - 1][n]), float(rows[c + 1][n])))
        factors.append(make_factor(n, round(lo, 6), round(hi, 6)))
    design = d / "design.csv"
    optimise_design("box-behnken", design, factors=factors, centre_points=b.centre_points, seed=ctx.manifest.seed,
                    responses=[RESPONSE], force=True)
    r = _batch(ctx, "bbd", design, d, b.replicates)
    return ({"design": design, "results": r.design_out, "run": d / "run" / "optimise_run.json"},
            {"target_deg": target, "centre_step": c + 1, "best_step": best + 1, "note": note,
             "factors": {f.name: [f.low, f.high] for f in factors}, "rows": _read_rows(r.design_out)})


def _fit_run(ctx: Context, d: Path):
    from gingercal.doe.commands import optimise_fit

    f = ctx.manifest.fit
    target = _target(ctx)
    factors = list(ctx.manifest.ascent.factors)
    res = optimise_fit(ctx.file("bbd", "results"), factors, RESPONSE, model=f.model, alpha=f.alpha, target=target,
                       solve_model=f.solve_model, seed=ctx.manifest.seed, json_path=d / "fit.json",
                       plots_dir=d / "plots", method=f.method)
    doc = res["document"]
    outputs = {"json": d / "fit.json"}
    outputs.update({f"plot_{p.stem}": p for p in sorted((d / "plots").glob("*.png"))})
    solve = doc.get("solve") or {}
    return outputs, {"target_deg": target, "method": f.method, "factors": factors,
                     "reachable": bool(doc.get("feasible")), "reachable_range": solve.get("reachable"),
                     "message": solve.get("message"), "solution": doc.get("solution")}


def _validate_run(ctx: Context, d: Path):
    from gingercal.doe.validate import optimise_validate

    v = ctx.manifest.validate
    s = ctx.manifest.scene
    r = optimise_validate(ctx.file("fit", "json"), d, _sim_materials(ctx), scene="repose",
                          clump=ctx.file("fill", "clump"), replicates=v.replicates, points=v.points,
                          seed=ctx.manifest.seed, flank=s.flank, measure=s.measure, scene_file=s.scene_file,
                          options=s.options,
                          design_replicates=ctx.manifest.bbd.replicates, progress=ctx.progress("validate"),
                          nearest=True, **ctx.batch())
    doc = json.loads((d / "optimise_validate.json").read_text(encoding="utf-8"))
    outputs = {"json": d / "optimise_validate.json"}
    if (d / "validation.png").is_file():
        outputs["plot"] = d / "validation.png"
    return outputs, {"points": doc.get("points"), "target": doc.get("target"),
                     "target_reachable": doc.get("target_reachable"),
                     "all_inside_prediction_interval": doc.get("all_inside_prediction_interval"),
                     "n_points": len(r.points)}


def _search_run(ctx: Context, d: Path):
    from gingercal.doe.factors import make_factor
    from gingercal.doe.sequential import optimise_search

    se = ctx.manifest.search
    s = ctx.manifest.scene
    target = _target(ctx)
    ranges = _factor_ranges(ctx, "search")
    b = ctx.batch()
    r = optimise_search(d, [make_factor(n, lo, hi) for n, (lo, hi) in ranges.items()], target, _sim_materials(ctx),
                        scene="repose", clump=ctx.file("fill", "clump"), flank=s.flank, measure=s.measure,
                        scene_file=s.scene_file, options=s.options, budget=se.budget, replicates=se.replicates,
                        seed=ctx.manifest.seed, **({"tol": se.tol} if se.tol is not None else {}),
                        **({"initial": se.initial} if se.initial is not None else {}),
                        workers=b["workers"], scheduler=b["scheduler"], cluster=b["cluster"], retries=b["retries"])
    outputs = {name: p for name, p in (("json", r.summary_path), ("csv", r.csv_path), ("plot", r.plot_path))
               if p is not None and Path(p).is_file()}
    return outputs, {"status": r.status, "message": r.message, "target_deg": target, "tol": r.tol,
                     "simulations": r.n_simulations, "budget": r.budget, "recommended": r.recommended,
                     "uncertainty": {k: v for k, v in (r.uncertainty or {}).items() if k != "coded"},
                     "factors": {n: list(v) for n, v in ranges.items()}}


# -- the final materials file ------------------------------------------------------------------------------


def _final_run(ctx: Context, d: Path):
    m = read_materials(_sim_materials(ctx))
    pp = [t for t in RANGE_TESTS if ctx.manifest.bench_step(t) is not None]
    notes = []
    if "fit" in ctx.records or "search" in ctx.records:
        fit = ctx.result("fit") if "fit" in ctx.records else _search_as_fit(ctx.result("search"))
        sol = fit.get("solution")
        if not sol:
            raise InputError(f"the fit gives no solution for {fit['target_deg']:.2f} deg (see "
                             f"{ctx.file('fit', 'json')}); check the design's responses")
        what = ("the recommended point of a solution set" if fit["reachable"] else
                "the NEAREST point: the target is out of the model's reach inside the design box")
        from gingercal.doe.scene_task import DEFAULT_MAP

        step = "fit" if "fit" in ctx.records else "search"
        fit_json = ctx.file(step, "json")
        updates = []
        for name, value in sol["factors"].items():
            target = DEFAULT_MAP.get(name)
            if target is None:
                continue
            section, prop = target.rsplit(".", 1)
            updates.append(Update(section, prop, Value(
                value=float(value), command=f"pipeline {step}", created=ctx.records[step].finished,
                source=f"response-surface solve for the angle of repose {fit['target_deg']:.2f} deg "
                       f"({fit['method']}); {what}",
                input=str(fit_json), input_sha256=sha256_file(fit_json), gingercal_version=__version__,
                note="not identifiable alone: every point of the solution set in fit.json gives the same "
                     "predicted angle")))
        m, ch = apply_updates(m, updates)
        notes += ch
    else:
        m, ch = _apply_bench(ctx, m, pp, _created(ctx, pp))
        notes += ch
    p = ctx.out / "materials.toml"
    atomic_write_text(p, dumps_materials(m))
    return {"materials": p}, {"changes": notes}


def _search_as_fit(r: dict) -> dict:
    """The GP search's outcome in the fit result's terms (its recommended point is simulated, not predicted)."""
    rec = r.get("recommended")
    return {"target_deg": r["target_deg"], "method": "gp sequential design", "reachable": r["status"] == "converged",
            "solution": {"factors": rec["factors"]} if rec else None}


def _final_inputs(ctx: Context) -> dict[str, Any]:
    d: dict[str, Any] = {"materials": _sim_materials(ctx)}
    if "fit" in ctx.records:
        d["fit"] = ctx.file("fit", "json")
    elif "search" in ctx.records:
        d["search"] = ctx.file("search", "json")
    else:
        d.update({f"csv_{t}": ctx.manifest.bench_step(t).csv for t in RANGE_TESTS if ctx.manifest.bench_step(t)})
    return d


# -- diagnose -----------------------------------------------------------------------------------------------


def _study(ctx: Context):
    from gingercal.diagnose.study import read_study

    s = ctx.manifest.diagnose
    study = read_study(s.study)
    f = ctx.manifest.fill
    kw: dict[str, Any] = {"materials": ctx.file("final-materials", "materials").resolve(),
                          "clump": ctx.file("fill", "clump").resolve(), "population": None,
                          "mesh": f.mesh.resolve(), "mesh_units": f.units}
    if s.repeats is not None:
        kw["repeats"] = s.repeats
    return dataclasses.replace(study, **kw)


def _diagnose_inputs(ctx: Context) -> dict[str, Any]:
    return {"study": ctx.manifest.diagnose.study, "materials": ctx.file("final-materials", "materials"),
            "clump": ctx.file("fill", "clump"), "mesh": ctx.manifest.fill.mesh}


def _diagnose_settings(ctx: Context) -> dict[str, Any]:
    """The options, and the measured data themselves (read from the study's CSVs): editing one reruns it."""
    from gingercal.diagnose.study import read_study

    study = read_study(ctx.manifest.diagnose.study)
    measured = {o.name: ([float(x) for x in o.measured.values] if o.measured.values is not None
                         else [o.measured.mean, o.measured.sd, o.measured.n]) for o in study.observations}
    return {**dataclasses.asdict(ctx.manifest.diagnose), "seed": ctx.manifest.seed, "measured": measured}


def _diagnose_run(ctx: Context, d: Path):
    from gingercal.diagnose.run import DiagnoseOptions, diagnose
    from gingercal.diagnose.study import write_study

    s = ctx.manifest.diagnose
    study = _study(ctx)
    write_study(d / "study.toml", study)
    kw: dict[str, Any] = {"levels": s.levels, "budget": s.budget, "verify": s.verify, "bootstrap": s.bootstrap,
                          "seed": ctx.manifest.seed}
    if s.effects is not None:
        kw["effects"] = s.effects
    b = ctx.batch()
    r = diagnose(study, out=d / "diagnosis", options=DiagnoseOptions(**kw), cache=d / "cache",
                 scheduler=b["scheduler"], cluster=b["cluster"], workers=b["workers"])
    outputs = {"study": d / "study.toml"}
    for name, fn in (("json", "result.json"), ("report", "report.md"), ("chart", "gap.png")):
        if (d / "diagnosis" / fn).is_file():
            outputs[name] = d / "diagnosis" / fn
    return outputs, {"verdict": r.verdict}


# -- the steps, in the lab's order ----------------------------------------------------------------------------


def _none(ctx: Context) -> dict[str, Any]:
    return {}


STEPS: tuple[Step, ...] = (
    Step("fill", "fill", "fill", lambda m: m.fill is not None,
         lambda ctx: {"mesh": ctx.manifest.fill.mesh, **_base_input(ctx)},
         lambda ctx: {"units": ctx.manifest.fill.units, "options": ctx.manifest.fill.options,
                      "density": _fill_density(ctx)}, _fill_run),
    *(_bench_step(t) for t in ("compression", "restitution", "sliding", "rolling", "pp-restitution", "pp-sliding",
                               "pp-rolling")),
    Step("materials", "materials", "bench", lambda m: True,
         lambda ctx: {**_base_input(ctx), **{f"csv_{t}": ctx.manifest.bench_step(t).csv for t in STEEL_TESTS
                                             if ctx.manifest.bench_step(t)}},
         lambda ctx: _bench_settings(ctx, STEEL_TESTS), _materials_run),
    Step("check", "check", "check", lambda m: m.check is not None, _check_inputs, _check_settings, _check_run),
    Step("repose-image", "repose-image", "repose_image", lambda m: m.repose_image is not None,
         lambda ctx: {"photos": list(ctx.manifest.repose_image.photos)},
         lambda ctx: {"options": ctx.manifest.repose_image.options}, _repose_run),
    Step("ascent", "ascent", "ascent", lambda m: m.ascent is not None, _ascent_inputs, _ascent_settings,
         _ascent_run),
    Step("bbd", "bbd", "bbd", lambda m: m.bbd is not None,
         lambda ctx: {**_sim_inputs(ctx), "ascent": ctx.file("ascent", "results"), **_target_inputs(ctx)},
         lambda ctx: {**dataclasses.asdict(ctx.manifest.bbd), **_scene_settings(ctx), "target": _target(ctx)},
         _bbd_run),
    Step("fit", "fit", "fit", lambda m: m.fit is not None,
         lambda ctx: {"results": ctx.file("bbd", "results")},
         lambda ctx: {**dataclasses.asdict(ctx.manifest.fit), "target": _target(ctx), "seed": ctx.manifest.seed},
         _fit_run),
    Step("validate", "validate", "validate", lambda m: m.validate is not None,
         lambda ctx: {**_sim_inputs(ctx), "fit": ctx.file("fit", "json")},
         lambda ctx: {**dataclasses.asdict(ctx.manifest.validate), **_scene_settings(ctx),
                      "design_replicates": ctx.manifest.bbd.replicates}, _validate_run),
    Step("search", "search", "search", lambda m: m.search is not None,
         lambda ctx: {**_sim_inputs(ctx), **_target_inputs(ctx)},
         lambda ctx: {**{k: v for k, v in dataclasses.asdict(ctx.manifest.search).items() if k != "factors"},
                      "factors": {n: list(v) for n, v in _factor_ranges(ctx, "search").items()},
                      **_scene_settings(ctx), "target": _target(ctx)}, _search_run),
    Step("final-materials", "final-materials", "materials", lambda m: True, _final_inputs, _none, _final_run),
    Step("diagnose", "diagnose", "diagnose", lambda m: m.diagnose is not None, _diagnose_inputs,
         _diagnose_settings, _diagnose_run),
)

#: Names ``--from`` / ``--until`` accept, in order (the seven bench steps answer to ``bench``).
STEP_NAMES: tuple[str, ...] = tuple(dict.fromkeys([s.cli_name for s in STEPS] + ["report"]))
