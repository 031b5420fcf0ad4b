"""The pipeline's report: ``DIR/report.md`` and a self-contained ``DIR/report.html``.

Built from what the steps recorded (their ``step.json`` results and the files
they wrote), so a rerun that does no simulation rewrites the same report.  The
sections follow the lab protocol: materials with provenance and uncertainty;
the bench tests and their simulated checks (the paper's tables); the clump; the
pile photos; the steepest ascent, the Box-Behnken design, its ANOVA and
surfaces; the solution set and its validation; the gap diagnosis; and how to
reproduce it all.  The prose is written to be pasted into a methods section.
"""

from __future__ import annotations

import json
from pathlib import Path

from gingercal._version import __version__
from gingercal.io.atomic import atomic_write_text
from gingercal.io.materials import CONTACT_PROPERTIES, SOLID_PROPERTIES, UNITS, read_materials
from gingercal.io.provenance import sha256_file, utc_now
from gingercal.pipeline.document import Bullets, Document, Figure, Heading, Para, Table, cell, rows, to_html, to_markdown


def _load(p: Path) -> dict:
    return json.loads(p.read_text(encoding="utf-8"))


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:+.2f} %"


def _ci(ci) -> str:
    return "–" if not ci or ci[0] is None else f"[{cell(float(ci[0]))}, {cell(float(ci[1]))}]"


#: The commands that write the published defaults (``gingercal materials init``, the pipeline's base).
DEFAULT_COMMANDS = ("materials init", "pipeline")


def origin(command: str) -> str:
    """A short name of where a value came from, for narrow tables."""
    if command in DEFAULT_COMMANDS:
        return "published default"
    if command.endswith("--inverse"):
        return "inverse: " + command.split()[1]
    if command.startswith("calibrate "):
        return "bench: " + command.split()[1]
    if command == "pipeline fit":
        return "repose solve"
    if command == "pipeline search":
        return "GP search"
    return command


def materials_rows(path: Path) -> list[tuple]:
    """``(where, property, value, unit, CI, n, source, command)`` of every value of a materials file."""
    m = read_materials(path)
    out = []

    def add(where, obj, props):
        for p in props:
            v = getattr(obj, p, None)
            if v is None:
                continue
            out.append((where, p, v.value, UNITS.get(p, ""), _ci(v.ci95), v.n, v.source, v.command))

    add(f"particle ({m.particle.name})", m.particle, SOLID_PROPERTIES)
    for name, w in m.walls.items():
        add(f"wall {name}", w, SOLID_PROPERTIES)
    for pair, c in m.contacts.items():
        add(pair, c, CONTACT_PROPERTIES)
    return out


def build(ctx, statuses) -> Document:
    """The report document from the finished records in ``ctx``."""
    m = ctx.manifest
    rec = ctx.records
    doc = Document(m.title or "gingercal calibration report")
    doc.add(Para(f"Made by gingercal {__version__} on {utc_now()} from the lab file {m.path.name} "
                 f"(SHA-256 {sha256_file(m.path)[:16]}…). Every number below was computed in this run or read from "
                 "a cached step whose inputs (by hash) and settings were unchanged; each step's folder holds its "
                 "files and a step.json recording what it was made from."))
    _scale(doc, ctx)
    _methods(doc, ctx)
    if (ctx.out / "materials.toml").is_file():
        doc.add(Heading("Materials"), Table(
            ("where", "property", "value", "unit", "95 % CI", "n", "source"),
            rows([(w, p, v, u, ci, n, s) for w, p, v, u, ci, n, s, _ in materials_rows(ctx.out / "materials.toml")]),
            "The final materials file (materials.toml). CI: t-interval of the bench repeats, or of the inverse "
            "calibration; a value from the response-surface solve has no CI because it is one point of a solution "
            "set (see Solution)."))
    _bench(doc, ctx)
    for step, section in SECTIONS:
        if step in rec:
            section(doc, ctx)
    doc.add(Heading("Steps of this run"), Table(
        ("step", "status", "seconds", "folder"),
        rows([(s.name, s.status, round(s.seconds, 1), s.folder) for s in statuses] + [("report", "ran", None, "")]),
        "cached: skipped because its inputs and settings were unchanged (the seconds are those of the run that "
        "made it)."))
    doc.add(Heading("Reproduce"), Para(f"gingercal pipeline {m.path.name} --out DIR  (gingercal {__version__}); "
                                       "the same lab file and inputs give the same numbers (every random step is "
                                       f"seeded from seed = {m.seed})."),
            Table(("input", "SHA-256"), rows(_inputs(ctx))))
    return doc


def _inputs(ctx) -> list[tuple]:
    m = ctx.manifest
    files = [m.path] + ([m.materials_base] if m.materials_base else []) + ([m.fill.mesh] if m.fill else [])
    files += [b.csv for b in m.bench]
    files += list(m.repose_image.photos) if m.repose_image else []
    files += [m.diagnose.study] if m.diagnose else []
    return [(p.name, sha256_file(p)[:16] + "…") for p in files]


def _scale(doc: Document, ctx) -> None:
    m = ctx.manifest
    items = []
    if m.fill:
        items.append(f"clump: {m.fill.mesh.name} filled with at most {m.fill.options.get('max_spheres', 'the default')}"
                     " spheres")
    if m.check:
        items.append(f"simulated bench tests: {', '.join(m.check.tests)}, {m.check.repeats} repeats each"
                     + (f"; inverse calibration of {', '.join(m.check.inverse)}" if m.check.inverse else ""))
    if m.scene:
        o = m.scene.options
        items.append(f"repose scene: {o.get('count', 'filled')} pieces in a {1000 * o.get('cylinder_diameter', 0.3):.0f}"
                     f" mm cylinder, {m.scene.flank} flank(s)")
    if m.ascent:
        items.append(f"steepest ascent: {m.ascent.steps} steps x {m.ascent.replicates} run(s)")
    if m.bbd:
        items.append(f"Box-Behnken: {len(m.ascent.factors)} factors, {m.bbd.centre_points} centre points, "
                     f"{m.bbd.replicates} run(s) a point")
    if m.validate:
        items.append(f"validation: {m.validate.points} point(s) x {m.validate.replicates} run(s)")
    if m.diagnose:
        items.append(f"diagnosis: {m.diagnose.repeats or 'the study''s'} repeats an observation, budget "
                     f"{m.diagnose.budget or 'unlimited'} simulations")
    if items:
        doc.add(Heading("Scale of this run"), Bullets(tuple(items)))


def _methods(doc: Document, ctx) -> None:
    m, rec = ctx.manifest, ctx.records
    s = []
    if "fill" in rec:
        f = rec["fill"].result
        s.append(f"The seed piece was represented by a rigid clump of {f['spheres']} overlapping spheres "
                 f"({f['method']} fill of the scan {f['mesh']}; mass {1000 * f['mass_kg']:.1f} g at "
                 f"{f['density']:.1f} kg/m³; union volume {f['metrics']['volume_error_pct']['value']:+.1f} % "
                 "against the scan's).")
    bench = [b.test for b in m.bench]
    if bench:
        s.append(f"Material and contact parameters were first taken from {len(bench)} bench tests "
                 f"({', '.join(bench)}), each value with a t-based 95 % confidence interval over its repeats.")
    if "check" in rec:
        c = rec["check"].result
        s.append(f"The particle–steel tests ({', '.join(c['checks'])}) were then simulated with the clump and the "
                 "bench values as DEM inputs" + (f"; {', '.join(c['inverse'])} were inverse-calibrated, i.e. the DEM "
                                                 "input was searched whose simulated mean matches the bench mean"
                                                 if c["inverse"] else "") + ".")
    if "ascent" in rec:
        a = rec["ascent"].result
        s.append(f"Particle–particle restitution, sliding and rolling friction were found by matching the angle of "
                 f"repose: a steepest-ascent path of {m.ascent.steps} steps across the bench ranges "
                 f"({', '.join(f'{k} {v[0]:g}–{v[1]:g}' for k, v in a['factors'].items())}), then a Box–Behnken "
                 "design centred on the step closest to the measured angle, a response surface in coded units "
                 "and a numeric solve for the measured angle.")
    if "repose-image" in rec:
        p = rec["repose-image"].result["pooled"]
        s.append(f"The measured angle, {p['mean_deg']:.2f}° (95 % CI {_ci(p['ci95'])}), is the mean of both flanks "
                 f"of {rec['repose-image'].result['n_ok']} pile photographs, each flank fitted by least squares "
                 "between 15 % and 85 % of the pile height.")
    if "validate" in rec:
        s.append("The recommended solution was simulated again with fresh seeds and compared with the target.")
    if "diagnose" in rec:
        s.append("Finally the remaining sim-to-real gap was diagnosed: each observation's gap against the combined "
                 "noise, and candidate unmodelled effects refitted and ranked by the gap they remove.")
    if s:
        doc.add(Heading("Methods"), Para(" ".join(s)))


def _bench(doc: Document, ctx) -> None:
    r = [(name.split(".", 1)[1], p, v["value"], v["unit"], _ci(v["ci95"]), v["n"], f"{cell(v['min'])}–{cell(v['max'])}")
         for name, rec in ctx.records.items() if name.startswith("bench.")
         for p, v in rec.result["parameters"].items()]
    if r:
        doc.add(Heading("Bench tests"), Table(("test", "parameter", "value", "unit", "95 % CI", "n", "range"), rows(r),
                                             "value: the lab's formula on the mean of the repeats' inputs; range: "
                                             "of the per-repeat values (it bounds the particle–particle design)."))


def _check(doc: Document, ctx) -> None:
    c = ctx.records["check"].result
    r = [(t, v["observable"], v["measured"], v["simulated"], _ci(v["simulated_ci95"]), _pct(v["observable_error"]),
          ", ".join(f"{k} {cell(x)}" for k, x in v["dem_input"].items()), _pct(v["parameter_error"]))
         for t, v in c["checks"].items()]
    doc.add(Heading("Simulated bench tests"), Table(
        ("test", "observable", "measured", "simulated", "sim. 95 % CI", "error", "DEM input", "parameter error"),
        rows(r), "Bench mean vs the mean of the simulated repeats with the bench value as DEM input (SI units, "
                 "angles in degrees); parameter error: the lab's formula on the simulated mean vs the bench value."))
    inv = []
    for t, v in c["inverse"].items():
        if "failed" in v:
            inv.append((t, "–", "–", "–", "–", "not found: " + v["failed"]))
        else:
            inv.append((t, v["property"], v["bench_value"], v["value"], _ci(v["ci95"]),
                        f"simulated {cell(v['simulated'])} vs bench {cell(v['target'])} ({v['trials']} trials)"
                        + ("" if v["matched"] else "; NOT inside the bench CI")))
    if inv:
        doc.add(Table(("test", "property", "bench value", "inverse value", "95 % CI", "match"), rows(inv),
                      "Inverse calibration: the DEM input whose simulated mean matches the bench mean, with the same "
                      "seeds at every trial; its CI combines the bench and simulated half-widths through the local "
                      "slope. The inverse value is what the materials file and every later simulation use."))


def _clump(doc: Document, ctx) -> None:
    f = ctx.records["fill"].result
    met = f["metrics"]
    def fmt(k: str, v: dict) -> str:
        pm = f" ± {v['ci95']:.2g}" if v.get("ci95") is not None else ""
        if k.endswith("pct"):
            return f"{v['value']:.2f}{pm} %"
        return f"{1000 * v['value']:.3g}" + (f" ± {1000 * v['ci95']:.2g}" if v.get("ci95") else "") + " mm"

    shape = [(k.replace("_pct", "").replace("_", " "), fmt(k, v)) for k, v in met.items()]
    doc.add(Heading("Clump"), Table(("quantity", "value"), rows(
        [("spheres", f["spheres"]), ("mass", f"{1000 * f['mass_kg']:.2f} g"),
         ("extents", " × ".join(f"{1000 * x:.1f}" for x in f["dimensions_m"]) + " mm")] + shape)),
        Figure(ctx.file("fill", "preview"), "The clump (three views) against the scan."))


def _photos(doc: Document, ctx) -> None:
    r = ctx.records["repose-image"].result
    t = [(k, v["n"], v["mean_deg"], v["sd_deg"], _ci(v["ci95"])) for k, v in
         (("left flank", r["left"]), ("right flank", r["right"]), ("both flanks", r["pooled"]),
          ("left − right", r["asymmetry_deg"]))]
    doc.add(Heading("Pile photographs"), Table(("", "n", "mean °", "SD °", "95 % CI"), rows(t),
                                             "both flanks: CI from the per-image means (the two flanks of one pile "
                                             "are not independent)." + (f" Not measurable: {', '.join(r['failed'])}."
                                                                         if r["failed"] else "")))
    for name in sorted(k for k in ctx.records["repose-image"].outputs if k.startswith("overlay_")):
        doc.add(Figure(ctx.file("repose-image", name), f"Overlay of {Path(ctx.records['repose-image'].outputs[name]).stem}:"
                       " outline, fitted band and both flank lines.", 640))


def _rows_table(rows_: list[dict], factors, extra=()) -> Table:
    head = ("run", *factors, *extra, "θ °")
    return Table(head, rows([(r["run_id"], *(float(r[f]) for f in factors), *(r[e] for e in extra),
                              float(r["theta_deg"]) if r.get("theta_deg") else None) for r in rows_]))


def _ascent(doc: Document, ctx) -> None:
    a = ctx.records["ascent"].result
    factors = list(a["factors"])
    target = ctx.records["bbd"].result["target_deg"] if "bbd" in ctx.records else None
    t = []
    for i, r in enumerate(a["rows"]):
        th = float(r["theta_deg"]) if r.get("theta_deg") else None
        err = abs(th - target) / target if th is not None and target else None
        t.append((i + 1, *(float(r[f]) for f in factors), th, "–" if err is None else f"{100 * err:.2f} %"))
    doc.add(Heading("Steepest ascent"), Table(("step", *factors, "θ °", "σ"), rows(t),
                                             "σ = |θ − target| / target; the design is centred on the step with the "
                                             "smallest σ."))


def _bbd(doc: Document, ctx) -> None:
    b = ctx.records["bbd"].result
    factors = list(b["factors"])
    doc.add(Heading("Box–Behnken design"),
            Para(f"Centred on ascent step {b['centre_step']}; levels " +
                 ", ".join(f"{k} {v[0]:g}–{v[1]:g}" for k, v in b["factors"].items()) +
                 f"; target {b['target_deg']:.2f}°." + (f" Note: {b['note']}." if b.get("note") else "")),
            _rows_table(b["rows"], factors, ("point_type",)))


def _fit(doc: Document, ctx) -> None:
    f = ctx.records["fit"].result
    fit = _load(ctx.file("fit", "json"))
    doc.add(Heading("Response surface"))
    model = fit.get("reduced_model") if fit.get("solve_model") == "reduced" else fit.get("full_model")
    if model:
        which = "reduced" if fit.get("solve_model") == "reduced" else "full"
        doc.add(Para(f"Model: {which} {fit.get('model_order', '')} in coded units (the fit summary suggested "
                     f"{fit.get('suggested_order', '–')}); R² {cell(model.get('r2'))}, "
                     f"adjusted R² {cell(model.get('adj_r2'))}, predicted R² {cell(model.get('pred_r2'))}, adequate "
                     f"precision {cell(model.get('adeq_precision'))}, CV {cell(model.get('cv_percent'))} %."))
        an = model.get("anova") or {}
        doc.add(Table(("source", "SS", "df", "MS", "F", "p"),
                      rows([(k, v.get("ss"), v.get("df"), v.get("ms"), v.get("f"), v.get("p")) for k, v in an.items()]),
                      "ANOVA of the fitted model (sums of squares of the simulated angle, deg²)."))
        co = model.get("coded_coefficients") or {}
        ac = model.get("actual_coefficients") or {}
        doc.add(Table(("term", "coded", "actual"), rows([(k, co[k], ac.get(k)) for k in co])))
    for name in sorted(k for k in ctx.records["fit"].outputs if k.startswith("plot_")):
        doc.add(Figure(ctx.file("fit", name), name.removeprefix("plot_").replace("_", " "), 560))
    sol = f.get("solution") or {}
    if sol:
        ss = fit.get("solution_set") or {}
        rng = ""
        if ss.get("n"):
            import numpy as np

            A = np.asarray(ss["actual"], dtype=float)
            rng = "; over the solution set: " + ", ".join(
                f"{n} {A[:, i].min():.3g}–{A[:, i].max():.3g}" for i, n in enumerate(f["factors"]))
        doc.add(Heading("Solution"), Para(
            ("The target is reachable inside the design box. " if f["reachable"] else
             f"The target is OUT OF REACH inside the design box ({f.get('message') or ''}); the point below is the "
             "nearest one. ")
            + "Recommended point: " + ", ".join(f"{k} = {v:.4g}" for k, v in sol["factors"].items())
            + f", predicted θ {cell(sol.get('predicted'))}°"
            + (f" (95 % prediction interval {_ci(sol.get('prediction_interval'))})" if sol.get("prediction_interval")
               else "") + rng + ". Many parameter sets give the same angle: the angle of repose alone does not "
                                "identify all three particle–particle parameters."))


def _validate(doc: Document, ctx) -> None:
    v = ctx.records["validate"].result
    t = [(p["label"], p["role"], ", ".join(f"{k} {cell(x)}" for k, x in p["factors"].items()), p["predicted"],
          _ci(p.get("prediction_interval")), p.get("simulated_mean"), p.get("n"),
          "–" if p.get("error_vs_target_percent") is None else f"{p['error_vs_target_percent']:+.2f} %",
          p.get("inside_pi")) for p in v["points"] or []]
    doc.add(Heading("Validation"), Table(("point", "role", "factors", "predicted °", "95 % PI", "simulated °", "n",
                                          "error vs target", "inside PI"), rows(t),
                                         f"target {cell(v.get('target'))}°"
                                         + ("" if v.get("target_reachable", True) else
                                            "; the target was out of reach: the nearest point was simulated")))
    if "plot" in ctx.records["validate"].outputs:
        doc.add(Figure(ctx.file("validate", "plot"), "Predicted (95 % PI) beside simulated (95 % CI) at each "
                       "validated point; the line is the target.", 560))


def _search(doc: Document, ctx) -> None:
    r = ctx.records["search"].result
    rec = r.get("recommended") or {}
    doc.add(Heading("GP sequential design"), Para(
        f"A Gaussian-process surrogate chose each next batch of simulations by the expected improvement towards "
        f"{r['target_deg']:.2f}° (tolerance {cell(r['tol'])}°): {r['simulations']} of {r['budget']} simulations, "
        f"status {r['status']} ({r['message']})."
        + (" Recommended point: " + ", ".join(f"{k} = {v:.4g}" for k, v in rec["factors"].items())
           + f", simulated {cell(rec.get('mean'))}° over {rec.get('n')} run(s)." if rec.get("factors") else "")))
    unc = r.get("uncertainty") or {}
    per = unc.get("factors") if isinstance(unc, dict) else None
    if isinstance(per, dict):
        doc.add(Table(("factor", "consistent range", "weighted 95 %"),
                      rows([(k, _ci(v.get("consistent_range")), _ci(v.get("weighted_ci95")))
                            for k, v in per.items()]),
                      "The parameter uncertainty the search leaves: the factor values whose GP prediction is within "
                      "the tolerance of the target with probability >= 0.5."))
    if "plot" in ctx.records["search"].outputs:
        doc.add(Figure(ctx.file("search", "plot"), "GP mean over the top two factors, the simulated points in "
                       "order, and the set consistent with the target.", 560))


def _diagnose(doc: Document, ctx) -> None:
    rec = ctx.records["diagnose"]
    doc.add(Heading("Sim-to-real gap"))
    verdict = rec.result.get("verdict") or {}
    text = verdict.get("text") or verdict.get("summary") or verdict.get("label")
    if text:
        doc.add(Para(f"Verdict: {text}"))
    if "json" in rec.outputs:
        d = _load(ctx.file("diagnose", "json"))
        budget = d.get("gap_budget") or []
        if budget:
            doc.add(Table(("statistic", "role", "measured", "simulated", "gap", "gap %", "z", "share"),
                          rows([(b["statistic"], b["role"], b["measured"], b["simulated"], b["gap"],
                                 f"{b['gap_pct']:+.1f} %", b["z"], f"{100 * b['share']:.0f} %"
                                 if b["share"] == b["share"] else "–") for b in budget]),
                          "Gap budget of the calibrated model (SI units, degrees): z = gap over the combined "
                          "measurement and simulation standard errors; share of the total squared z."))
        ranking = d.get("ranking") or []
        if ranking:
            doc.add(Table(("effect", "score", "P(best)", "estimate", "held-out gap reduction"),
                          rows([(r["effect"], r.get("score"), r.get("p_best"), _estimate(r),
                                 _pct(r.get("holdout_gap_reduction")).replace("+", "")) for r in ranking]),
                          "Candidate effects, each re-fitted on the calibration observations; score: the chi-square "
                          "it removes less a penalty per added parameter."))
        concl = d.get("can_conclude") or []
        if concl:
            doc.add(Bullets(tuple(str(c) for c in concl)))
        tests = d.get("discriminating_tests") or []
        if tests:
            doc.add(Para("The added test that would discriminate best between the leading explanations: "
                         + "; ".join(str(t.get("test") or t.get("scene")) for t in tests[:2]) + "."))
    if "chart" in rec.outputs:
        doc.add(Figure(ctx.file("diagnose", "chart"), "Gap per observation for the baseline and each candidate "
                       "effect; ranking with its uncertainty."))
    if "report" in rec.outputs:
        doc.add(Para(f"The diagnosis' own report: {rec.outputs['report']}."))


#: The report's sections after the bench tests, in order, each written when its step has a record.
SECTIONS = (("check", _check), ("fill", _clump), ("repose-image", _photos), ("ascent", _ascent), ("bbd", _bbd),
            ("fit", _fit), ("validate", _validate), ("search", _search), ("diagnose", _diagnose))


def _estimate(r: dict) -> str:
    est = r.get("estimate")
    return cell(est) + (f" {_ci(r['ci95'])}" if r.get("ci95") else "")


def write_report(ctx, statuses) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` into the output folder; returns their paths."""
    doc = build(ctx, statuses)
    md, page = ctx.out / "report.md", ctx.out / "report.html"
    atomic_write_text(md, to_markdown(doc, ctx.out))
    atomic_write_text(page, to_html(doc))
    return md, page
