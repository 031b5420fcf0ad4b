"""``gingercal optimise run``: a design's simulations as a resumable batch, responses into the design CSV."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import List, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from gingercal import api
from gingercal.cli.console import console, emit_json, err_console, fmt, note, table
from gingercal.cli.optimise import optimise_app
from gingercal.errors import BatchError, InputError

_STYLE = {"skipped": "dim", "finished": "green", "retrying": "yellow", "failed": "bold red"}


def _maps(values: List[str] | None) -> dict[str, str]:
    out = {}
    for v in values or []:
        name, sep, target = v.partition("=")
        if not sep or not name.strip() or not target.strip():
            raise InputError(f"--map {v!r}: expected FACTOR=SECTION.PROPERTY, e.g. e1=particle-particle.restitution")
        out[name.strip()] = target.strip()
    return out


def _sets(values: List[str] | None) -> dict:
    import tomllib

    out = {}
    for v in values or []:
        key, sep, lit = v.partition("=")
        try:
            if not sep:
                raise ValueError
            out[key.strip()] = tomllib.loads(f"v = {lit}")["v"]
        except (ValueError, tomllib.TOMLDecodeError):
            raise InputError(f"--set {v!r}: expected KEY=VALUE with a TOML value (count=60, strike_off=false)") from None
    return out


# Options that `optimise run` and `optimise validate` share (an OptionInfo is only a default: one serves both).
CLUMP = typer.Option(None, "--clump", help="One clump file (*.clump.json).")
POPULATION = typer.Option(None, "--population", help="A population file.")
WORKERS = typer.Option(None, "--workers", help="Local process pool size (default: CPU count; 0: in this process).")
SCHEDULER = typer.Option(None, "--scheduler", help="Dask scheduler address (tcp://host:8786).")
CLUSTER = typer.Option(None, "--cluster", help="local:N: start a local Dask cluster of N workers.")
FLANK = typer.Option("pooled", "--flank", help="Repose response: pooled (both flanks), left or right.")
MEASURE = typer.Option("image", "--measure", help="Repose response measured on the rendered view (image, as the lab's "
                       "photo) or on the particle positions (positions: more robust for small piles).")
SCENE_FILE = typer.Option(None, "--scene-file", help="Scene TOML: options and engine settings.")
SET = typer.Option(None, "--set", help="Scene option KEY=VALUE (TOML literal), over the scene file.")
RETRIES = typer.Option(2, "--retries", help="Extra attempts for a failed or lost run.")


@contextmanager
def batch_progress(label: str):
    """A rich progress bar for a batch; yields the runner's progress callback that drives it."""
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=err_console, transient=False) as bar:
        job = bar.add_task(label, total=None)

        def progress(folder: str, status: str, done: int, total: int) -> None:
            bar.update(job, total=total, completed=done, description=f"{label} · {folder} {status}")
            if status != "skipped":
                bar.console.print(f"[{_STYLE.get(status, '')}]{folder}: {status}[/]")

        yield progress


def run(
    design: Path = typer.Argument(..., help="Design CSV from 'gingercal optimise design'."),
    out: Path = typer.Option(..., "--out", "-o", help="Batch folder: runs/<run>/, the filled design CSV, optimise_run.json."),
    materials: Path = typer.Option(..., "--materials", help="Base materials.toml; each run writes a copy with its row's values."),
    scene: Optional[str] = typer.Option(None, "--scene", help="Scene of 'gingercal simulate' (default repose, or the "
                                        "scene file's; repose: the angle is the response)."),
    clump: Optional[Path] = CLUMP,
    population: Optional[Path] = POPULATION,
    map_: Optional[List[str]] = typer.Option(None, "--map", help="FACTOR=SECTION.PROPERTY, repeatable (defaults: e1, f3, f4 -> "
                                             "particle-particle restitution, sliding_friction, rolling_friction)."),
    replicates: int = typer.Option(1, "--replicates", help="Runs per design row, each with its own seed."),
    seed: int = typer.Option(0, "--seed", help="Base seed (run seed = seed + 1000 x replicate + std order)."),
    workers: Optional[int] = WORKERS,
    scheduler: Optional[str] = SCHEDULER,
    cluster: Optional[str] = CLUSTER,
    flank: str = FLANK,
    measure: str = MEASURE,
    response: Optional[str] = typer.Option(None, "--response", help="Response column to fill (default: the design's one)."),
    scene_file: Optional[Path] = SCENE_FILE,
    set_: Optional[List[str]] = SET,
    retries: int = RETRIES,
    in_place: bool = typer.Option(False, "--in-place", help="Fill the design CSV itself instead of a copy in --out."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the gingercal.optimise_run summary here."),
) -> None:
    """Simulate every design row (with replicates) and fill the response column; a rerun skips finished runs."""
    with batch_progress("optimise run") as progress:
        r = api.optimise_run(design, out, materials, scene=scene or (None if scene_file else "repose"), clump=clump, population=population,
                             mapping=_maps(map_), replicates=replicates, seed=seed, flank=flank,
                             measure=measure, response=response,
                             scene_file=scene_file, options=_sets(set_) or None, workers=workers,
                             scheduler=scheduler, cluster=cluster, retries=retries, in_place=in_place,
                             progress=progress)
    names = list(r.runs[0]["params"]) if r.runs else []
    errors = any(x["error"] for x in r.runs)
    rows = []
    for x in r.runs:
        rows.append([x["run"], *(fmt(x["params"][n]) for n in names), x["seed"],
                     # table() escapes its cells (data, not markup): a style tag here printed literally
                     x["status"], x["attempts"] or "",
                     fmt(x["response"]) if x["response"] is not None else "—"] + ([x["error"] or ""] if errors else []))
    console.print(table(f"Runs ({r.observable} → column {r.response_column})",
                        ["run", *names, "seed", "status", "attempts", r.observable] + (["error"] if errors else []),
                        rows))
    rep = r.report
    console.print(f"{len(rep.finished)} run(s) finished, {len(rep.skipped)} already done, "
                  f"{len(rep.retried)} retried, {len(rep.failed)} failed in {rep.wall_s:.1f} s; "
                  f"{len(r.responses)} response(s) written to {r.design_out}")
    for rid, why in r.notes.items():
        note(f"{rid}: {why}")
    for rid, why in r.missing.items():
        note(f"{rid}: response left empty ({why})")
    emit_json(json_path, r.to_json())
    if not rep.ok:
        raise BatchError(f"{design}: {len(rep.failed)} run(s) failed after {retries} retries "
                         f"({', '.join(rep.failed)}); rerun the same command to retry them, finished runs are kept")


def register(app: typer.Typer) -> None:
    # the optimise group itself is registered by gingercal.cli.optimise; this adds its `run` command
    optimise_app.command("run")(run)
