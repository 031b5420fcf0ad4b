"""``gingercal optimise validate``: simulate the solve's recommended point and a spread of its solution set."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from gingercal import api
from gingercal.cli.console import console, emit_json, err_console, fmt, note, table
from gingercal.cli.optimise import optimise_app
from gingercal.cli.optimise_run import (CLUMP, CLUSTER, FLANK, MEASURE, POPULATION, RETRIES, SCENE_FILE, SCHEDULER, SET,
                                        WORKERS, _maps, _sets, batch_progress)
from gingercal.errors import BatchError


def _iv(v) -> str:
    return f"{fmt(v[0])} … {fmt(v[1])}" if v else "—"


def validate(
    fit_json: Path = typer.Argument(..., help="The --json of 'gingercal optimise fit' with a solve (--target)."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder: runs/<point>/, optimise_validate.json, validation.png."),
    materials: Path = typer.Option(..., "--materials", help="Base materials.toml (the one the design's runs used)."),
    scene: Optional[str] = typer.Option(None, "--scene", help="Scene of 'gingercal simulate' (default repose)."),
    clump: Optional[Path] = CLUMP,
    population: Optional[Path] = POPULATION,
    map_: Optional[List[str]] = typer.Option(None, "--map", help="FACTOR=SECTION.PROPERTY, repeatable (as optimise run)."),
    replicates: int = typer.Option(3, "--replicates", help="Simulations per point, each with its own seed."),
    points: int = typer.Option(3, "--points", help="The recommended point plus POINTS−1 spread over the solution set."),
    seed: int = typer.Option(0, "--seed", help="Base seed (run seed = seed + 1000 x replicate + 500 + point)."),
    design_replicates: int = typer.Option(1, "--design-replicates", help="Replicates averaged into each design "
                                          "response (optimise run --replicates)."),
    workers: Optional[int] = WORKERS,
    scheduler: Optional[str] = SCHEDULER,
    cluster: Optional[str] = CLUSTER,
    flank: str = FLANK,
    measure: str = MEASURE,
    scene_file: Optional[Path] = SCENE_FILE,
    set_: Optional[List[str]] = SET,
    retries: int = RETRIES,
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the gingercal.optimise_validate JSON here."),
) -> None:
    """Simulate the solution (recommended point and a spread of the solution set) and compare with the prediction."""
    with batch_progress("optimise validate") as progress:
        r = api.optimise_validate(fit_json, out, materials, scene=scene or (None if scene_file else "repose"),
                                  clump=clump, population=population, mapping=_maps(map_), replicates=replicates,
                                  points=points, seed=seed, flank=flank, measure=measure, scene_file=scene_file,
                                  options=_sets(set_) or None, workers=workers, scheduler=scheduler, cluster=cluster,
                                  retries=retries, design_replicates=design_replicates, progress=progress)
    names = list(r.points[0]["factors"]) if r.points else []
    rows = []
    for p in r.points:
        inside = {True: "yes", False: "NO", None: "—"}[p["inside_pi"]]
        rows.append([p["label"], p["role"], *(fmt(p["factors"][n]) for n in names), fmt(p["predicted"]),
                     _iv(p["prediction_interval"]), fmt(p["simulated_mean"]) if p["simulated_mean"] is not None else "—",
                     _iv(p["simulated_ci95"]), p["n"],
                     fmt(p["error_vs_target_percent"]) if p["error_vs_target_percent"] is not None else "—", inside])
    tgt = f" vs target {r.target:g}" if r.target is not None else ""
    console.print(table(f"Validation of the solution ({r.observable}){tgt}",
                        ["point", "role", *names, "predicted", "95 % PI (mean of n)", "simulated mean", "95 % CI",
                         "n", "error % vs target", "inside PI"], rows,
                        caption="PI: the model's 95 % prediction interval of the mean of the point's n replicates; "
                                "CI: t interval of the simulated mean"))
    inside = [p["inside_pi"] for p in r.points if p["inside_pi"] is not None]
    rep = r.report
    console.print(f"{sum(inside)} of {len(inside)} simulated mean(s) inside the prediction interval; "
                  f"{len(rep.finished)} run(s) finished, {len(rep.skipped)} already done, {len(rep.failed)} failed "
                  f"in {rep.wall_s:.1f} s")
    for p in r.points:
        for why in p["missing"]:
            note(f"{p['label']}: {why}")
    if r.plot_path is not None:
        err_console.print(f"wrote {r.plot_path}")
    err_console.print(f"wrote {r.summary_path}")
    emit_json(json_path, r.to_json())
    if not rep.ok:
        raise BatchError(f"{fit_json}: {len(rep.failed)} validation run(s) failed after {retries} retries "
                         f"({', '.join(rep.failed)}); rerun the same command to retry them, finished runs are kept")


def register(app: typer.Typer) -> None:
    # the optimise group is registered by gingercal.cli.optimise; this adds its `validate` command
    optimise_app.command("validate")(validate)
