"""``gingercal simulate SCENE``: a bench test as a DEM simulation over many repeats (parse, call, render)."""

from __future__ import annotations

import tomllib
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, List, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from gingercal import api
from gingercal.cli.console import console, emit_json, err_console, note, table
from gingercal.errors import InputError


def parse_sets(items: List[str] | None) -> dict[str, Any]:
    """``KEY=VALUE`` pairs, each VALUE a TOML literal (``2.5``, ``true``, ``"across"``; bare words are strings)."""
    out: dict[str, Any] = {}
    for it in items or []:
        if "=" not in it:
            raise InputError(f"--set: found {it!r}, expected KEY=VALUE")
        k, v = (x.strip() for x in it.split("=", 1))
        try:
            out[k] = tomllib.loads(f"v = {v}")["v"]
        except tomllib.TOMLDecodeError:
            out[k] = v
    return out


@contextmanager
def scene_progress(label: str, repeats: int | None) -> Iterator[Any]:
    """A rich progress bar over the repeats (open-ended when None), its text the live simulated time, steps/s and kinetic energy."""
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=err_console, transient=False) as prog:
        task = prog.add_task(label, total=repeats)

        def update(d: dict) -> None:
            if d.get("event") == "repeat_done":
                prog.advance(task)
                return
            prog.update(task, description=f"{label} #{d['repeat'] + 1} {d['phase']}: t {d['time']:.3f} s, "
                                          f"{d['steps_per_s']:.0f} steps/s, KE {d['kinetic_energy']:.2e} J")

        yield update


def render_run(run: Any) -> None:
    """The summary table of a scene run and its flags."""
    rows = []
    for name, s in run.summary.items():
        if not any(name in r.observables for r in run.repeats):
            continue  # not asked for (a custom scene reports the groups its [output] names)
        rows.append([name + (" *" if name == run.primary else ""), s.unit, s.mean, s.sd, list(s.ci95) if s.n > 1 else None,
                     s.n])
    console.print(table(f"{run.title}: {len(run.repeats)} repeats, seed {run.seed}",
                        ["observable", "unit", "mean", "SD", "95 % CI", "n"], rows,
                        caption=f"* the apparent parameter; rolling model {run.engine.rolling_model}"))
    if run.resumed:
        note(f"{run.resumed} repeat(s) read back from an earlier run of the same inputs")
    for flag, n in run.flags.items():
        note(f"{n} repeat(s): {flag}")


def simulate_cmd(
    scene: Optional[str] = typer.Argument(None, help="drop, tilt, roll, repose or custom (or take it from --scene-file)."),
    clump: Optional[Path] = typer.Option(None, "--clump", help="A *.clump.json (every repeat uses it)."),
    population: Optional[Path] = typer.Option(None, "--population", help="A population file (repeat i uses clump "
                                                                          "i mod n)."),
    materials: Path = typer.Option(..., "--materials", help="materials.toml (the particle-steel pair)."),
    repeats: int = typer.Option(10, "--repeats", help="Number of repeats (the bench used 30)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the orientations (repeat i: default_rng([seed, i]))."),
    out: Path = typer.Option(..., "--out", help="Output folder: result.json, repeats/, vtk/."),
    scene_file: Optional[Path] = typer.Option(None, "--scene-file", help="Scene TOML: the key scene, and tables options and engine."),
    sets: Optional[List[str]] = typer.Option(None, "--set", help="Scene option KEY=VALUE (repeatable), over the "
                                                                  "scene file."),
    vtk_every: Optional[float] = typer.Option(None, "--vtk-every", help="ParaView snapshots every this many "
                                                                        "simulated seconds."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the result document here."),
) -> None:
    """Run a bench test as a simulation with the scene's observable per repeat, mean, SD and 95 % CI."""
    label = scene or (scene_file.name if scene_file else "scene")
    with scene_progress(label, repeats) as progress:
        run = api.simulate(scene, out, materials, clump=clump, population=population, repeats=repeats, seed=seed,
                           scene_file=scene_file, options=parse_sets(sets), snapshot_every=vtk_every,
                           progress=progress)
    render_run(run)
    console.print(f"wrote {Path(out) / 'result.json'}")
    emit_json(json_path, run.to_json())


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_cmd)
