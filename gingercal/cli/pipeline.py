"""``gingercal pipeline LAB.toml --out DIR``: the lab's whole chain, each step cached, with a report."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.live import Live
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from gingercal import api
from gingercal.cli.console import console, emit_json, err_console, table

_STYLE = {"ran": "green", "cached": "cyan", "failed": "bold red", "not run": "dim"}


def pipeline(
    manifest: Path = typer.Argument(..., help="A gingercal.pipeline lab file (e.g. samples/lab.toml)."),
    out: Path = typer.Option(..., "--out", help="Output folder: one folder per step, materials.toml, "
                             "report.md, report.html, summary.json."),
    until: Optional[str] = typer.Option(None, "--until", help="Stop after this step."),
    from_step: Optional[str] = typer.Option(None, "--from", help="Run this step and every later one again, "
                                            "even when cached (the earlier ones must be finished)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local processes for the batch steps "
                                          "(over the lab file's [run] workers)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address for the batch "
                                            "steps (tcp://host:8786)."),
    cluster: Optional[str] = typer.Option(None, "--cluster", help="Start a local Dask cluster for the batch "
                                          "steps: local:N."),
    no_report: bool = typer.Option(False, "--no-report", help="Do not write report.md / report.html."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the summary JSON here."),
) -> None:
    """Run the lab's chain: fill, bench calibrations, simulation checks and inverse calibrations, pile photos,
    steepest ascent, Box-Behnken, fit and solve, validation, diagnosis, report. A step whose inputs (by hash)
    and settings are unchanged is skipped; a killed run resumes."""
    progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        console=err_console, transient=True)
    tasks: dict[str, int] = {}

    def on_step(st) -> None:
        if st.status == "running":
            err_console.print(f"[bold]▶ {st.name}[/bold] …")
            return
        style = _STYLE.get(st.status, "")
        extra = f" ({st.seconds:.1f} s)" if st.status == "ran" else ""
        err_console.print(f"  [{style}]{st.status}[/{style}] {st.name}{extra}")
        if st.name in tasks:
            progress.remove_task(tasks.pop(st.name))

    def on_batch(step: str, run: str, status: str, done: int, total: int) -> None:
        if step not in tasks:
            tasks[step] = progress.add_task(f"{step} simulations", total=total)
        progress.update(tasks[step], completed=done, total=total)

    try:
        with Live(progress, console=err_console, transient=True, refresh_per_second=4):
            r = api.run_pipeline(manifest, out, until=until, from_step=from_step, workers=workers,
                                 scheduler=scheduler, cluster=cluster, report=not no_report, on_step=on_step,
                                 on_batch=on_batch)
    except api.PipelineError:
        _overview(out)
        raise
    _overview(out)
    _materials_table(r.materials_path)
    console.print(f"wrote {r.materials_path}" + (f", {r.html_path}, {r.report_path}" if r.html_path else "")
                  + f", {r.summary_path}")
    emit_json(json_path, r.summary)


def _overview(out: Path) -> None:
    import json

    p = out / "summary.json"
    if not p.is_file():
        return
    doc = json.loads(p.read_text(encoding="utf-8"))
    rows = [[s["step"], s["status"], round(s["seconds"], 1), _short(s)] for s in doc["steps"]]
    n = {k: sum(1 for s in doc["steps"] if s["status"] == k) for k in _STYLE}
    console.print(table(f"Pipeline {doc['manifest']['path']} -> {out}", ["step", "status", "s", "note"], rows,
                        caption=", ".join(f"{v} {k}" for k, v in n.items() if v)))


def _materials_table(path: Path) -> None:
    """The calibrated values: one row per property with its CI and where it came from."""
    from gingercal.pipeline.report import DEFAULT_COMMANDS, materials_rows, origin

    if not path.is_file():
        return
    rows = [[where.split(" (")[0], prop, value, ci, origin(command)]
            for where, prop, value, unit, ci, n, source, command in materials_rows(path)
            if command not in DEFAULT_COMMANDS]
    console.print(table(f"Calibrated values in {path}", ["where", "property", "value", "95 % CI", "from"], rows,
                        caption="every other value is the published default; report.md gives each value's "
                                "source and provenance"))


def _short(s: dict) -> str:
    """A few words on what the step found (the full message of a failure is printed below the table)."""
    r = s.get("result") or {}
    if s["status"] == "failed":
        return "see the error below"
    if s["step"] == "fill" and r:
        return f"{r['spheres']} spheres, {r['mass_kg'] * 1000:.1f} g"
    if s["step"] == "repose-image" and r.get("pooled"):
        return f"{r['n_ok']} photo(s): {r['pooled']['mean_deg']:.2f} deg"
    if s["step"] == "fit" and r:
        sol = r.get("solution") or {}
        f = ", ".join(f"{k} {v:.3g}" for k, v in (sol.get("factors") or {}).items())
        return ("target reachable: " + f) if r.get("reachable") else "target out of reach"
    if s["step"] == "diagnose" and r.get("verdict"):
        return str(r["verdict"].get("kind", "")).replace("_", " ")
    return ""


def register(app: typer.Typer) -> None:
    app.command("pipeline")(pipeline)
