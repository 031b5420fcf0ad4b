"""``gingercal optimise search --method gp``: a GP sequential design that simulates towards a target value."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from gingercal import api
from gingercal.cli.console import console, emit_json, err_console, fmt, note, table
from gingercal.cli.optimise import optimise_app
from gingercal.cli.optimise_run import _STYLE, _maps, _sets
from gingercal.errors import ConvergenceError, InputError


def _iv(v) -> str:
    return f"{fmt(v[0])} … {fmt(v[1])}" if v else "—"


def search(
    out: Path = typer.Option(..., "--out", "-o", help="Search folder: runs/, search_state.json, optimise_search.json, "
                             "evaluations.csv, search.png."),
    factor: List[str] = typer.Option(..., "--factor", "-f", help="NAME=LOW:HIGH[:UNIT], repeatable: the search box."),
    target: float = typer.Option(..., "--target", help="The response value to reach (repose: the measured angle)."),
    budget: int = typer.Option(..., "--budget", help="Most simulations, replicates included."),
    materials: Path = typer.Option(..., "--materials", help="Base materials.toml; each run writes a copy with its values."),
    method: str = typer.Option("gp", "--method", help="gp (Gaussian-process sequential design; the only method)."),
    tol: Optional[float] = typer.Option(None, "--tol", help="Tolerance on |simulated mean − target| and on the GP's SD "
                                        "there (response units; default --target-se, else 1 % of the target)."),
    target_se: Optional[float] = typer.Option(None, "--target-se", help="Standard error of the measured target: "
                                              "the tolerance when --tol is not given."),
    scene: Optional[str] = typer.Option(None, "--scene", help="Scene of 'gingercal simulate' (default repose)."),
    clump: Optional[Path] = typer.Option(None, "--clump", help="One clump file (*.clump.json)."),
    population: Optional[Path] = typer.Option(None, "--population", help="A population file."),
    map_: Optional[List[str]] = typer.Option(None, "--map", help="FACTOR=SECTION.PROPERTY, repeatable (as optimise run)."),
    initial: Optional[int] = typer.Option(None, "--initial", help="Runs of the initial Latin hypercube (default 2k+2)."),
    batch_size: Optional[int] = typer.Option(None, "--batch-size", help="Points per sequential batch (default: the "
                                             "number of workers)."),
    replicates: int = typer.Option(3, "--replicates", help="Runs of the recommended point before it can meet the target."),
    seed: int = typer.Option(0, "--seed", help="Seed of the initial design, the candidates, the GP and the runs."),
    gp_kernel: str = typer.Option("matern52", "--gp-kernel", help="GP kernel: matern52, rbf or quadratic+matern52."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local process pool size (default: CPU count; 0: in this process)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address (tcp://host:8786)."),
    cluster: Optional[str] = typer.Option(None, "--cluster", help="local:N: start a local Dask cluster of N workers."),
    flank: str = typer.Option("pooled", "--flank", help="Repose response: pooled (both flanks), left or right."),
    scene_file: Optional[Path] = typer.Option(None, "--scene-file", help="Scene TOML: options and engine settings."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="Scene option KEY=VALUE (TOML literal), over the scene file."),
    retries: int = typer.Option(2, "--retries", help="Extra attempts for a failed or lost run."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the gingercal.optimise_search JSON here."),
) -> None:
    """Simulate towards a target: a space-filling start, then GP-chosen batches until a point meets the target.

    Exits 5 when the budget is spent first or the target is out of reach (after the tables and the JSON).
    A rerun of the same command continues an interrupted search without repeating a simulation."""
    from gingercal.doe.factors import parse_factor_option

    factors = [parse_factor_option(f) for f in factor]
    if tol is not None and target_se is not None:
        raise InputError("give --tol or --target-se, not both")
    if target_se is not None and not target_se > 0:
        raise InputError(f"--target-se {target_se}: expected a positive standard error")
    tol_used = tol if tol is not None else target_se
    if tol_used is None:
        note(f"no --tol or --target-se: tolerance 1 % of the target, {0.01 * abs(target):g}")
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=err_console, transient=False) as bar:
        job = bar.add_task("optimise search", total=budget)
        done_before = {"n": 0, "batch": 0}

        def on_batch(b: int, kind: str, planned: int, total: int) -> None:
            done_before["batch"] = b
            bar.update(job, description=f"optimise search · batch {b} ({kind}), {planned} of {total} simulations planned")

        def progress(folder: str, status: str, done: int, total: int) -> None:
            if status in ("finished", "skipped"):
                done_before["n"] += 1
                bar.update(job, completed=done_before["n"])
            if status != "skipped":
                bar.console.print(f"[{_STYLE.get(status, '')}]batch {done_before['batch']} · {folder}: {status}[/]")

        r = api.optimise_search(out, factors, target, materials, scene=scene or (None if scene_file else "repose"),
                                clump=clump, population=population, mapping=_maps(map_), flank=flank,
                                scene_file=scene_file, options=_sets(set_) or None, method=method, budget=budget,
                                tol=tol_used, initial=initial, batch_size=batch_size, replicates=replicates,
                                seed=seed, kernel=gp_kernel, workers=workers, scheduler=scheduler, cluster=cluster,
                                retries=retries, progress=progress, on_batch=on_batch)
    names = [f.name for f in factors]
    rows = [[p["point"], p["run_id"], *(fmt(p["factors"][n]) for n in names), p["n"],
             fmt(p["mean"]) if p["mean"] is not None else "—", fmt(p.get("gp_mean")), fmt(p.get("gp_sd"))]
            for p in r.points]
    kinds = {e["run_id"]: e["kind"] for e in r.evaluations if e["replicate"] == 1}
    for row in rows:
        row.insert(2, kinds.get(row[1], ""))
    console.print(table(f"Evaluated points ({r.n_simulations} simulations of {r.budget}), in order",
                        ["#", "run", "batch kind", *names, "n", "simulated mean", "GP mean", "GP SD"], rows))
    rec = r.recommended
    if rec is not None:
        console.print(table(f"Recommended point ({r.status})",
                            [*names, "n", "simulated mean", "SD", f"error vs {r.target:g}", "error %", "GP mean", "GP SD"],
                            [[*(fmt(rec["factors"][n]) for n in names), rec["n"], fmt(rec["mean"]), fmt(rec["sd"]),
                              fmt(rec["error"]), fmt(rec["error_percent"]), fmt(rec["gp_mean"]), fmt(rec["gp_sd"])]],
                            caption="the evaluated point whose GP mean is nearest the target; simulated over its replicates"))
    u = r.uncertainty
    if u is not None:
        console.print(table(
            f"Parameter uncertainty left: P(|f − {r.target:g}| < {r.tol:g}) under the GP",
            ["factor", f"consistent range (P ≥ {u['p_threshold']:g})", "width", "weighted mean", "weighted 95 %", "width"],
            [[n, _iv(v["consistent_range"]), fmt(v["consistent_width"]), fmt(v["weighted_mean"]),
              _iv(v["weighted_ci95"]), fmt(v["weighted_ci95_width"])] for n, v in u["factors"].items()],
            caption=f"{u['n_consistent']} of {u['n_sampled']} Sobol points of the box consistent "
                    f"({100 * u['fraction']:.3g} %); weighted by the probability"))
    console.print(f"{r.status}: {r.message} ({r.wall_s:.1f} s)")
    for n in r.notes:
        note(n)
    for p in (r.plot_path, r.csv_path, r.summary_path):
        if p is not None:
            err_console.print(f"wrote {p}")
    emit_json(json_path, r.to_json())
    if not r.converged:
        raise ConvergenceError(r.message)


def register(app: typer.Typer) -> None:
    # the optimise group is registered by gingercal.cli.optimise; this adds its `search` command
    if not any(c.name == "search" for c in optimise_app.registered_commands):
        optimise_app.command("search")(search)
