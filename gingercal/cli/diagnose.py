"""``gingercal diagnose run|twin|effects``: the sim-to-real gap — where, which effect, how far it shrinks."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from gingercal import api
from gingercal.cli.console import console, emit_json, err_console, fmt, note, table

diagnose_app = typer.Typer(help="Locate the sim-to-real gap, name the unmodelled effect, show how far it shrinks.",
                           no_args_is_help=True)


def _progress_bar(label: str):
    bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=err_console, transient=False)
    job = bar.add_task(label, total=None)

    def update(d: dict) -> None:
        bar.update(job, total=d["total"], completed=d["done"], description=f"{label} · {d['stage']}")

    return bar, update


@diagnose_app.command("run")
def run_cmd(
    study: Path = typer.Argument(..., help="Study file (TOML, format gingercal.study; docs/diagnose.md)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder: result.json, report.md, gap.png, profiles.png, runs/."),
    effects: Optional[str] = typer.Option(None, "--effects", help="Comma-separated library effects (default: all; "
                                                                  "see 'gingercal diagnose effects')."),
    levels: int = typer.Option(4, "--levels", help="Simulated levels of each effect's parameter (>= 3)."),
    budget: Optional[int] = typer.Option(None, "--budget", help="Most scene simulations to run; parts are dropped in a "
                                                                "stated order to fit."),
    verify: int = typer.Option(3, "--verify", help="Most leading candidates simulated and refined at their fitted "
                                                   "points (those within 10 of the best surrogate score)."),
    extra_tests: bool = typer.Option(True, "--extra-tests/--no-extra-tests", help="Look for the test that would decide."),
    bootstrap: int = typer.Option(200, "--bootstrap", help="Parametric bootstrap draws of the ranking."),
    seed: int = typer.Option(0, "--seed", help="Seed of the bootstraps (simulations use the study's seed)."),
    cache: Optional[Path] = typer.Option(None, "--cache", help="Run cache shared between diagnoses (default OUT/runs)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local process pool size (default: CPU count; 0: in "
                                                                  "this process)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address (tcp://host:8786)."),
    cluster: Optional[str] = typer.Option(None, "--cluster", help="local:N: start a local Dask cluster of N workers."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the gingercal.diagnosis document here."),
) -> None:
    """Diagnose a study: the gap budget, the ranked candidate effects, the gap after, the deciding test."""
    from gingercal.diagnose.run import DEFAULT_EFFECTS

    names = tuple(e.strip() for e in effects.split(",") if e.strip()) if effects else DEFAULT_EFFECTS
    bar, update = _progress_bar("diagnose")
    with bar:
        d = api.diagnose(study, out, api.DiagnoseOptions(effects=names, levels=levels, budget=budget, verify=verify,
                                                        extra_tests=extra_tests, bootstrap=bootstrap, seed=seed),
                         cache=cache, scheduler=scheduler, cluster=cluster, workers=workers, progress=update)
    doc = d.doc
    rows = [[r["statistic"], r["role"], fmt(r["measured"]), fmt(r["simulated"]), f"{fmt(r['gap'])} {r['unit']}",
             fmt(r["gap_pct"]), fmt(r["z"]), fmt(r["share"])] for r in doc["gap_budget"]]
    console.print(table("Where: the gap budget (baseline = the calibrated model)",
                        ["statistic", "role", "measured", "simulated", "gap", "gap %", "z", "share"], rows))
    for r in doc["gap_budget"]:
        if r.get("parts"):
            note(f"within {r['observation']}: " + "; ".join(f"{p['part']} {fmt(p['gap'])} {r['unit']} (z {fmt(p['z'])})"
                                                           for p in r["parts"]))
    rows = [[k, r["effect"], f"{fmt(r['estimate'])} [{fmt(r['ci95'][0])}, {fmt(r['ci95'][1])}]", fmt(r["score"]),
             f"[{fmt(r['score_ci90'][0])}, {fmt(r['score_ci90'][1])}]", fmt(r["p_best"]), fmt(r["delta_chi2_means"]),
             fmt(r["p_fit"]),
             fmt(100 * r["holdout_gap_reduction"])] for k, r in enumerate(doc["ranking"], start=1)]
    console.print(table("Which: the candidate effects",
                        ["rank", "effect", "estimate [95 % CI]", "score", "90 % CI", "P(best)", "Δχ² (means)", "fit p",
                         "held-out gap reduction %"], rows))
    for e, why in doc["unavailable_effects"].items():
        note(f"not examined: {why}")
    if doc["discriminating_tests"]:
        t = doc["discriminating_tests"][0]
        what = "mean" if t.get("statistic", "mean") == "mean" else "SD"
        note(f"the test that would decide: {t['test']} ({fmt(t['separation_z'])} SE apart on its {what} at "
             f"{t['bench_repeats']} bench repeats)")
    for c in doc["can_conclude"]:
        note(c)
    console.print(f"[bold]{doc['verdict']['text']}[/]", markup=True, highlight=False)
    c = doc["cost"]
    console.print(f"{c['simulations_run']} simulations run, {c['simulations_reused']} reused, "
                  f"{c['wall_seconds']:.0f} s; wrote {out / 'report.md'}, {out / 'gap.png'}")
    emit_json(json_path, doc)


@diagnose_app.command("twin")
def twin_cmd(
    template: Path = typer.Option(..., "--template", help="Template study: observations, model, bench spread."),
    effect: str = typer.Option(..., "--effect", help="Library effect, an out-of-library mechanism "
                                                     "(rolling_convention, no_tension) or none."),
    strength: Optional[float] = typer.Option(None, "--strength", help="The effect's parameter value (hidden from the "
                                                                      "diagnosis)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the twin bench (orientations and noise)."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder: study.toml (the synthetic bench) and answer.json."),
    repeats: int = typer.Option(30, "--repeats", help="Bench repeats per observation."),
    noise: Optional[float] = typer.Option(None, "--noise", help="Measurement noise SD as a fraction of each mean "
                                                                "(default: the template bench's relative spread)."),
    cache: Optional[Path] = typer.Option(None, "--cache", help="Run cache (default OUT/runs)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local process pool size."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the answer key here."),
) -> None:
    """Make a synthetic bench study with an effect switched on at a hidden strength, and its answer key."""
    bar, update = _progress_bar("twin")
    with bar:
        r = api.make_twin(template, out, effect, strength, seed, repeats, noise, cache=cache, workers=workers,
                          progress=lambda f, s, d, t: update({"stage": effect, "done": d, "total": t}))
    key = r["answer_key"]
    rows = [[name, fmt(v["clean_mean"]), fmt(v["noise_sd"]), fmt(v["noisy_mean"]), v["n"]]
            for name, v in key["observations"].items()]
    console.print(table(f"Twin bench: {effect}" + (f" = {strength:g}" if key["strength"] is not None else ""),
                        ["observation", "clean mean", "noise SD", "bench mean", "n"], rows))
    console.print(f"wrote {r['study']} and {r['answer']} (keep the answer away from the diagnosis)")
    emit_json(json_path, key)


@diagnose_app.command("effects")
def effects_cmd(json_path: Optional[Path] = typer.Option(None, "--json", help="Write the library as JSON here.")) -> None:
    """List the effect library: each effect's parameter, bounds and physical story."""
    from gingercal.diagnose.effects import LIBRARY
    from gingercal.diagnose.twin import OUTSIDE

    rows = [[e.name, e.title, e.parameter, e.unit, f"{e.lower:g} .. {e.upper:g}", "—" if e.off is None else f"{e.off:g}"]
            for e in LIBRARY.values()]
    console.print(table("The effect library (stories: --json or docs/diagnose.md)",
                        ["effect", "what", "parameter", "unit", "bounds", "off at"], rows))
    console.print(table("Out-of-library mechanisms (twin experiments only)", ["name", "what"],
                        [[k, v[0]] for k, v in OUTSIDE.items()]))
    emit_json(json_path, {"library": [e.describe() for e in LIBRARY.values()],
                          "outside": {k: v[0] for k, v in OUTSIDE.items()}})


def register(app: typer.Typer) -> None:
    app.add_typer(diagnose_app, name="diagnose")


__all__ = ["register"]
