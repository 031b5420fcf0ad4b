"""``gingercal pipeline LAB.toml --out DIR``: run the lab's chain, each step cached by the hashes of its inputs.

The steps (:data:`gingercal.pipeline.steps.STEPS`, then the report) run in
order; each writes into its own folder under ``DIR`` and is skipped when a
finished record with the same key is there (see
:mod:`gingercal.pipeline.cache`).  ``until`` stops after a step; ``from_step``
runs that step and all after it again even when cached, and needs every
earlier step finished.  A failing step raises a :class:`PipelineError`
naming it and its manifest section; everything finished before it stays.
``DIR/summary.json`` (format ``gingercal.pipeline-summary``, version 2) lists
what ran, what was cached and what failed, and is written whatever happens.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from gingercal._version import __version__
from gingercal.errors import GingercalError, InputError
from gingercal.io.atomic import write_json
from gingercal.io.provenance import file_record, provenance
from gingercal.pipeline import cache
from gingercal.pipeline.manifest import Manifest, read_manifest
from gingercal.pipeline.steps import STEP_NAMES, STEPS, Context, Step

log = logging.getLogger(__name__)

SUMMARY_FORMAT = "gingercal.pipeline-summary"
SUMMARY_FORMAT_VERSION = 2


class PipelineError(GingercalError):
    """A step of the pipeline failed; the message names the step, its manifest section and the cause."""

    def __init__(self, message: str, step: str, exit_code: int = 2):
        super().__init__(message)
        self.step = step
        self.exit_code = exit_code


@dataclass
class StepStatus:
    """What happened to one step in this invocation: ``ran``, ``cached``, ``failed`` or ``not run``."""

    name: str
    folder: str
    status: str
    seconds: float = 0.0
    message: str = ""
    result: dict = field(default_factory=dict)
    exit_code: int = 0


@dataclass
class PipelineResult:
    """What :func:`run_pipeline` did: the statuses in order, the records, the summary document."""

    manifest: Manifest
    out: Path
    steps: list[StepStatus]
    records: dict[str, cache.StepRecord]
    summary_path: Path
    summary: dict
    report_path: Path | None = None
    html_path: Path | None = None

    @property
    def materials_path(self) -> Path:
        return self.out / "materials.toml"

    @property
    def ran(self) -> list[str]:
        return [s.name for s in self.steps if s.status == "ran"]


def _check_step_name(name: str | None, option: str) -> None:
    if name is not None and name not in STEP_NAMES:
        raise InputError(f"{option} {name!r}: not a step; steps are {', '.join(STEP_NAMES)}")


def run_pipeline(manifest: str | os.PathLike, out: str | os.PathLike, until: str | None = None,
                 from_step: str | None = None, workers: int | None = None, scheduler: str | None = None,
                 cluster: str | None = None, report: bool = True,
                 on_step: Callable[[StepStatus], None] | None = None,
                 on_batch: Callable[[str, str, str, int, int], None] | None = None) -> PipelineResult:
    """Run the lab file's chain into ``out``.

    Parameters
    ----------
    manifest : path-like
        A ``gingercal.pipeline`` TOML lab file.
    out : path-like
        The output folder (created if needed); one folder per step.
    until, from_step : str, optional
        Stop after this step / run this step and the later ones again (names in :data:`STEP_NAMES`).
    workers, scheduler, cluster
        Where the batch steps run (over ``[run] workers``): a local pool, a Dask scheduler address, or a local
        Dask cluster (``local:N``).
    report : bool
        Write ``report.md`` and ``report.html`` at the end.
    on_step : callable(StepStatus), optional
        Called when a step starts (status ``running``) and when it ends.
    on_batch : callable(step, run, status, done, total), optional
        Progress of the batch steps' simulations.

    Raises
    ------
    PipelineError
        A step failed (``.step`` names it); the summary is written first.
    """
    man = read_manifest(manifest)
    _check_step_name(until, "--until")
    _check_step_name(from_step, "--from")
    if until and from_step and STEP_NAMES.index(until) < STEP_NAMES.index(from_step):
        raise InputError(f"--until {until} comes before --from {from_step}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(man, out, workers=workers, scheduler=scheduler, cluster=cluster, on_batch=on_batch)
    statuses: list[StepStatus] = []
    forced = False
    stopped = False
    error: PipelineError | None = None
    for step in STEPS:
        if not step.enabled(man):
            continue
        if stopped:
            statuses.append(StepStatus(step.name, step.folder, "not run", message=f"after --until {until}"))
            continue
        forced = forced or (from_step is not None and step.cli_name == from_step)
        st = _run_step(ctx, step, force=forced, before_from=from_step is not None and not forced, on_step=on_step)
        statuses.append(st)
        if st.status == "failed":
            error = PipelineError(st.message, step.name, st.exit_code)
            break
        if until is not None and step.cli_name == until and _last_of_group(step, man):
            stopped = True
    report_path = html_path = None
    if error is None and report and not stopped:
        st, report_path, html_path = _report(ctx, statuses, on_step)
        statuses.append(st)
        if st.status == "failed":
            error = PipelineError(st.message, "report", st.exit_code)
    summary = _summary(man, out, statuses, ctx)
    summary_path = out / "summary.json"
    write_json(summary_path, summary)
    if error is not None:
        raise error
    return PipelineResult(man, out, statuses, dict(ctx.records), summary_path, summary, report_path, html_path)


def _last_of_group(step: Step, man: Manifest) -> bool:
    later = [s for s in STEPS[STEPS.index(step) + 1:] if s.enabled(man)]
    return not (step.group and later and later[0].group == step.group)


def _run_step(ctx: Context, step: Step, force: bool, before_from: bool,
              on_step: Callable[[StepStatus], None] | None) -> StepStatus:
    where = f"step {step.name} ([{step.section}] of {ctx.manifest.path})"
    try:
        inputs = step.inputs(ctx)
        settings = step.settings(ctx)
        key, basis = cache.step_key(step.name, settings, inputs)
    except GingercalError as exc:
        return _done(StepStatus(step.name, step.folder, "failed", message=f"{where}: {exc}",
                                exit_code=exc.exit_code), on_step)
    rec = None if force else cache.load_record(ctx.out, step.folder, step.name, key)
    if rec is not None:
        ctx.records[step.name] = rec
        return _done(StepStatus(step.name, step.folder, "cached", rec.seconds, result=rec.result), on_step)
    if before_from:
        return _done(StepStatus(step.name, step.folder, "failed",
                                message=f"{where}: has no finished result for its present inputs, so --from cannot "
                                        "start after it; run without --from first", exit_code=3), on_step)
    if on_step is not None:
        on_step(StepStatus(step.name, step.folder, "running"))
    t0 = time.perf_counter()
    try:
        d = cache.begin(ctx.out, step.folder, key)
        outputs, result = step.run(ctx, d)
        rec = cache.finish(ctx.out, step.folder, step.name, key, basis, outputs, result, time.perf_counter() - t0)
    except GingercalError as exc:
        log.debug("step %s failed", step.name, exc_info=True)
        return _done(StepStatus(step.name, step.folder, "failed", time.perf_counter() - t0, f"{where}: {exc}",
                                exit_code=exc.exit_code), on_step)
    ctx.records[step.name] = rec
    return _done(StepStatus(step.name, step.folder, "ran", rec.seconds, result=rec.result), on_step)


def _done(st: StepStatus, on_step: Callable[[StepStatus], None] | None) -> StepStatus:
    if on_step is not None:
        on_step(st)
    return st


def _report(ctx: Context, statuses: list[StepStatus], on_step) -> tuple[StepStatus, Path | None, Path | None]:
    from gingercal.pipeline.report import write_report

    if on_step is not None:
        on_step(StepStatus("report", "", "running"))
    t0 = time.perf_counter()
    try:
        md, html = write_report(ctx, statuses)
    except GingercalError as exc:
        return _done(StepStatus("report", "", "failed", time.perf_counter() - t0, f"step report: {exc}",
                                exit_code=exc.exit_code), on_step), None, None
    return _done(StepStatus("report", "", "ran", time.perf_counter() - t0), on_step), md, html


def _summary(man: Manifest, out: Path, statuses: list[StepStatus], ctx: Context) -> dict[str, Any]:
    inputs: dict[str, Any] = {"manifest": man.path}
    inputs.update({f"bench.{b.test}": b.csv for b in man.bench})
    return {
        "format": SUMMARY_FORMAT,
        "format_version": SUMMARY_FORMAT_VERSION,
        "gingercal_version": __version__,
        "title": man.title,
        "manifest": file_record(man.path),
        "materials": {"path": "materials.toml"} if (out / "materials.toml").is_file() else None,
        "steps": [{"step": s.name, "folder": s.folder, "status": s.status, "seconds": round(s.seconds, 3),
                   "message": s.message, "key": ctx.records[s.name].key if s.name in ctx.records else None,
                   "result": s.result}
                  for s in statuses],
        "provenance": provenance("pipeline", inputs, {"out": str(out)}),
    }


__all__ = ["PipelineError", "PipelineResult", "STEP_NAMES", "StepStatus", "run_pipeline"]
