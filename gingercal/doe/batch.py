"""The batch runner: every run of a design in its own folder, results written atomically, reruns skip
finished work, failed or lost runs retried and reported; a local process pool by default, or Dask.

A *task* is any picklable callable ``task(spec, folder) -> dict``: it reads the
run's parameters from ``spec`` (a :class:`RunSpec`), may write files into
``folder``, and returns a JSON-able result.  The runner wraps it so that the
result lands in ``folder/result.json`` (format ``gingercal.batch_result``)
before the run counts as finished; nothing finished is lost if the batch, a
worker or the machine dies.
"""

from __future__ import annotations

import concurrent.futures as cf
from concurrent.futures.process import BrokenProcessPool
import logging
import math
import multiprocessing
import os
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

from gingercal.errors import BatchError, FileFormatError, InputError
from gingercal.io.atomic import read_json, write_json
from gingercal.io.provenance import provenance, utc_now

log = logging.getLogger(__name__)

RESULT_FORMAT = "gingercal.batch_result"
RESULT_VERSION = 1
RESULT_FILE = "result.json"
ERROR_FILE = "error.json"
ATTEMPTS_FILE = "attempts.log"

#: Relative tolerance when checking a stored result's parameters against the design row.
PARAM_MATCH_REL = 1e-12


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch.

    ``run_id`` names the folder; ``params`` maps factor name -> actual level;
    ``seed`` is the run's random seed; ``replicate`` counts from 1.
    """

    run_id: str
    params: Mapping[str, float]
    seed: int = 0
    replicate: int = 1

    @property
    def folder_name(self) -> str:
        return self.run_id if self.replicate == 1 else f"{self.run_id}_rep{self.replicate}"


@dataclass
class BatchReport:
    """What a batch did.

    ``finished``: folder names run to completion now; ``skipped``: already
    finished before (matching parameters); ``retried``: folder -> attempts
    taken when more than one (failures or lost workers); ``failed``: folder ->
    last error message; ``results``: folder -> the task's result dict.
    """

    finished: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    retried: dict[str, int] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    results: dict[str, dict] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.failed


def specs_from_design(design, replicates: int = 1, base_seed: int = 0) -> list[RunSpec]:
    """One :class:`RunSpec` per design row (standard order) and replicate; seed = base + 1000·replicate + std order."""
    if replicates < 1:
        raise InputError(f"replicates {replicates}: expected ≥ 1")
    names = [f.name for f in design.factors]
    out = []
    for rep in range(1, replicates + 1):
        for i, row in enumerate(design.actual):
            out.append(RunSpec(f"r{i + 1:03d}", {n: float(v) for n, v in zip(names, row)},
                               seed=base_seed + 1000 * rep + i + 1, replicate=rep))
    return out


def _params_match(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    if set(a) != set(b):
        return False
    return all(math.isclose(float(a[k]), float(b[k]), rel_tol=PARAM_MATCH_REL, abs_tol=1e-300) for k in a)


def finished_result(folder: Path, spec: RunSpec) -> dict | None:
    """The stored result of ``spec`` in ``folder``, or None if the run has not finished.

    Raises
    ------
    BatchError
        If a result is there for other parameters or another seed (a stale
        folder from a different design): it is never silently reused or overwritten.
    """
    path = folder / RESULT_FILE
    if not path.exists():
        return None
    try:
        doc = read_json(path, RESULT_FORMAT)
    except FileFormatError:
        # unreadable is impossible for an atomic write unless edited by hand: treat as not finished
        log.warning("%s: unreadable result, running again", path)
        return None
    if not _params_match(doc.get("params", {}), spec.params) or doc.get("seed") != spec.seed:
        raise BatchError(
            f"{path}: holds a result for params {doc.get('params')} seed {doc.get('seed')}, expected params "
            f"{dict(spec.params)} seed {spec.seed}; move the folder away or use another batch folder"
        )
    return doc


def execute_run(task: Callable[[RunSpec, Path], dict], spec: RunSpec, folder: str) -> dict:
    """Run ``task`` for ``spec`` in ``folder`` on whatever process gets it; write the result atomically.

    Returns ``{"ok", "folder", "attempt", "result" | "error"}``.  Runs on workers:
    it must stay importable and free of CLI code.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # Dask may rerun a task whose worker died after the result was written: the finished
    # result stands, unchanged, and the rerun is not counted as an attempt.
    done = finished_result(folder, spec)
    if done is not None:
        return {"ok": True, "folder": spec.folder_name, "attempt": int(done.get("attempts", 1)),
                "result": done["result"]}
    with open(folder / ATTEMPTS_FILE, "a", encoding="utf-8") as fh:
        fh.write(f"{utc_now()} pid={os.getpid()} host={socket.gethostname()}\n")
    attempt = sum(1 for _ in open(folder / ATTEMPTS_FILE, encoding="utf-8"))
    t0 = time.perf_counter()
    try:
        result = task(spec, folder)
        if not isinstance(result, Mapping):
            raise TypeError(f"task returned {type(result).__name__}, expected a dict")
    except Exception as exc:  # the task's own failure: recorded, reported, retried by the runner
        err = {"format": "gingercal.batch_error", "format_version": 1, "run": spec.folder_name,
               "attempt": attempt, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
               "created": utc_now()}
        write_json(folder / ERROR_FILE, err)
        return {"ok": False, "folder": spec.folder_name, "attempt": attempt, "error": err["error"]}
    doc = {
        "format": RESULT_FORMAT, "format_version": RESULT_VERSION, "run_id": spec.run_id,
        "replicate": spec.replicate, "params": dict(spec.params), "seed": spec.seed,
        "result": dict(result), "attempts": attempt, "wall_s": time.perf_counter() - t0,
        "created": utc_now(), "host": socket.gethostname(), "pid": os.getpid(),
        "provenance": provenance("optimise batch run", parameters={
            "run_id": spec.run_id, "replicate": spec.replicate, "params": dict(spec.params), "seed": spec.seed,
            "task": getattr(task, "__qualname__", type(task).__qualname__)}),
    }
    write_json(folder / RESULT_FILE, doc)
    try:
        (folder / ERROR_FILE).unlink()
    except FileNotFoundError:
        pass
    return {"ok": True, "folder": spec.folder_name, "attempt": attempt, "result": doc["result"]}


class _Executor:
    """A minimal submit/as-completed interface over a process pool, Dask, or the calling process."""

    lost_errors: tuple[type[BaseException], ...] = ()

    def submit(self, fn, *args):  # pragma: no cover - interface
        raise NotImplementedError

    def as_completed(self, futures):  # pragma: no cover - interface
        raise NotImplementedError

    def reset(self) -> None:
        """Make the executor usable again after a lost worker (a process pool breaks as a whole)."""

    def close(self) -> None:
        pass


class _SerialExecutor(_Executor):
    def submit(self, fn, *args):
        f: cf.Future = cf.Future()
        try:
            f.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - surfaced through the future like a pool would
            f.set_exception(exc)
        return f

    def as_completed(self, futures):
        return list(futures)


def _share_cores(threads: int) -> None:
    # a pool worker's Numba thread count, set before Numba starts its threads
    if "numba" in sys.modules:
        sys.modules["numba"].set_num_threads(min(threads, sys.modules["numba"].config.NUMBA_NUM_THREADS))
    else:
        os.environ["NUMBA_NUM_THREADS"] = str(threads)


class _PoolExecutor(_Executor):
    lost_errors = (BrokenProcessPool,)

    def __init__(self, workers: int):
        self.workers = workers
        self._pool = self._new()

    def _new(self):
        # spawn: no fork of a process holding Numba/BLAS threads; each worker gets its share of the cores
        # for its parallel kernels (two workers each with two threads on two cores ran 4-7x slower)
        threads = max(1, (os.cpu_count() or 1) // self.workers)
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                      initializer=_share_cores, initargs=(threads,))

    def submit(self, fn, *args):
        return self._pool.submit(fn, *args)

    def as_completed(self, futures):
        return cf.as_completed(futures)

    def reset(self):
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new()

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)


class _DaskExecutor(_Executor):
    def __init__(self, scheduler: str | None = None, local_workers: int | None = None):
        try:
            from distributed import Client, LocalCluster
            from distributed.scheduler import KilledWorker
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise InputError("Dask scheduling needs the 'distributed' package (pip install 'dask[distributed]')") from exc
        self.lost_errors = (KilledWorker,)
        self._cluster = None
        if scheduler is not None:
            self.client = Client(scheduler)
        else:
            self._cluster = LocalCluster(n_workers=local_workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            self.client = Client(self._cluster)

    def submit(self, fn, *args):
        # pure=False: a retry must run again, not return a cached failure
        return self.client.submit(fn, *args, pure=False)

    def as_completed(self, futures):
        from distributed import as_completed

        return as_completed(futures)

    def close(self):
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(scheduler: str | None = None, cluster: str | None = None, workers: int | None = None) -> _Executor:
    """``scheduler`` (a Dask scheduler address), ``cluster`` (``local:N``: start a local Dask cluster of N
    worker processes), or by default a local process pool of ``workers`` (default: CPU count);
    ``workers=0`` runs in the calling process."""
    if scheduler and cluster:
        raise InputError("give --scheduler ADDRESS or --cluster local:N, not both")
    if cluster is not None:
        kind, _, n = cluster.partition(":")
        if kind != "local" or not n.isdigit() or int(n) < 1:
            raise InputError(f"--cluster {cluster!r}: expected local:N with N ≥ 1")
        return _DaskExecutor(local_workers=int(n))
    if scheduler is not None:
        return _DaskExecutor(scheduler=scheduler)
    if workers == 0:
        return _SerialExecutor()
    return _PoolExecutor(workers or os.cpu_count() or 1)


def run_batch(
    task: Callable[[RunSpec, Path], dict],
    specs: Sequence[RunSpec],
    root: str | os.PathLike,
    retries: int = 2,
    scheduler: str | None = None,
    cluster: str | None = None,
    workers: int | None = None,
    executor: _Executor | None = None,
    progress: Callable[[str, str, int, int], None] | None = None,
) -> BatchReport:
    """Run every spec not yet finished under ``root``; retry failed or lost runs up to ``retries`` times.

    Parameters
    ----------
    task
        ``task(spec, folder) -> dict``; must be picklable (a module-level function or object).
    specs
        The runs; their ``folder_name`` values must be unique.
    root
        Batch folder; run ``s`` lives in ``root / s.folder_name``.
    retries
        Extra attempts after the first, for a run whose task raised or whose worker was lost.
    progress
        Optional ``progress(folder, status, done, total)`` callback, status one of
        ``skipped``, ``finished``, ``retrying``, ``failed``.

    Returns
    -------
    BatchReport
        Failed runs are in ``report.failed``; the caller decides whether that is
        an error (the CLI exits with :class:`~gingercal.errors.BatchError`'s code).
    """
    root = Path(root)
    names = [s.folder_name for s in specs]
    if len(set(names)) != len(names):
        raise InputError("batch: two runs share a folder name; run ids and replicates must be unique")
    if retries < 0:
        raise InputError(f"retries {retries}: expected ≥ 0")
    t0 = time.perf_counter()
    report = BatchReport()
    total = len(specs)
    todo: list[RunSpec] = []
    for s in specs:
        doc = finished_result(root / s.folder_name, s)
        if doc is not None:
            report.skipped.append(s.folder_name)
            report.results[s.folder_name] = doc["result"]
            if progress:
                progress(s.folder_name, "skipped", len(report.skipped), total)
        else:
            todo.append(s)
    if not todo:
        report.wall_s = time.perf_counter() - t0
        return report
    ex = executor or make_executor(scheduler, cluster, workers)
    tries = {s.folder_name: 0 for s in todo}
    by_name = {s.folder_name: s for s in todo}
    try:
        pending = list(todo)
        while pending:
            futs = {}
            for s in pending:
                tries[s.folder_name] += 1
                futs[ex.submit(execute_run, task, s, str(root / s.folder_name))] = s.folder_name
            pending = []
            lost = False
            for fut in ex.as_completed(list(futs)):
                name = futs[fut]
                try:
                    out = fut.result()
                except ex.lost_errors as exc:
                    lost = True
                    out = {"ok": False, "folder": name, "error": f"worker lost ({type(exc).__name__})"}
                    # a pool breaks as a whole: runs that had finished before it broke are on disk
                    doc = finished_result(root / name, by_name[name])
                    if doc is not None:
                        out = {"ok": True, "folder": name, "attempt": doc.get("attempts", 1), "result": doc["result"]}
                except Exception as exc:  # noqa: BLE001 - e.g. unpicklable task: a failure of this run
                    out = {"ok": False, "folder": name, "error": f"{type(exc).__name__}: {exc}"}
                if out["ok"]:
                    report.finished.append(name)
                    report.results[name] = out["result"]
                    attempts = int(out.get("attempt", tries[name]))
                    if attempts > 1:
                        report.retried[name] = attempts
                    if progress:
                        progress(name, "finished", len(report.finished) + len(report.skipped), total)
                elif tries[name] <= retries:
                    log.warning("run %s: %s; retrying", name, out["error"])
                    pending.append(by_name[name])
                    report.retried[name] = tries[name] + 1
                    if progress:
                        progress(name, "retrying", len(report.finished) + len(report.skipped), total)
                else:
                    report.failed[name] = out["error"]
                    if progress:
                        progress(name, "failed", len(report.finished) + len(report.skipped), total)
            if lost:
                ex.reset()
    finally:
        if executor is None:
            ex.close()
    report.wall_s = time.perf_counter() - t0
    return report


def gather_responses(specs: Iterable[RunSpec], root: str | os.PathLike, key: str) -> dict[str, dict[str, float]]:
    """run_id -> {"mean", "sd", "n"} of result field ``key`` over the finished replicates under ``root``."""
    import numpy as np

    root = Path(root)
    vals: dict[str, list[float]] = {}
    for s in specs:
        doc = finished_result(root / s.folder_name, s)
        if doc is None:
            continue
        if key not in doc["result"]:
            raise BatchError(f"{root / s.folder_name / RESULT_FILE}: no result field {key!r}; "
                             f"fields are {', '.join(doc['result'])}")
        vals.setdefault(s.run_id, []).append(float(doc["result"][key]))
    return {r: {"mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1)) if len(v) > 1 else float("nan"), "n": len(v)}
            for r, v in vals.items()}
