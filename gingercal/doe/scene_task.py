"""`optimise run`: every design row simulated as a scene with the row's factor values in a copy of the materials.

Each run of the batch (a design row and replicate, :class:`~gingercal.doe.batch.RunSpec`) writes its own
``materials.toml`` (the base file with the row's values set, each recorded as set by ``optimise run``) and runs
the scene through :func:`gingercal.scenes.runner.simulate` in its folder; the batch runner
(:mod:`gingercal.doe.batch`) makes the result atomic, skips finished runs on a rerun and retries failed or lost
ones. The responses (by default the repose angle with both flanks pooled) are gathered into the design CSV's
response column, ready for ``gingercal optimise fit``.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from gingercal.doe.batch import RunSpec, BatchReport, finished_result, run_batch, specs_from_design
from gingercal.errors import BatchError, InputError
from gingercal.io.atomic import read_json, to_jsonable, write_json
from gingercal.io.design_csv import fill_responses, read_design_csv
from gingercal.io.materials import (
    CONTACT_PROPERTIES, SOLID_PROPERTIES, Update, Value, apply_updates, read_materials, write_materials,
)
from gingercal.io.provenance import provenance, sha256_file, utc_now

log = logging.getLogger(__name__)

FORMAT = "gingercal.optimise_run"
FORMAT_VERSION = 1

#: Factor names of method.md's particle-particle study -> the materials value each one sets.
DEFAULT_MAP = {
    "e1": "contacts.particle-particle.restitution",
    "f3": "contacts.particle-particle.sliding_friction",
    "f4": "contacts.particle-particle.rolling_friction",
}

#: The result field of each scene that is the response; for repose also per flank.
REPOSE_RESPONSE = {"pooled": "angle_image_deg", "left": "angle_image_left_deg", "right": "angle_image_right_deg"}
#: The same from the particle positions (surface profiles over several azimuths) instead of the rendered view:
#: ``measure="positions"`` (more robust for small, lumpy piles; not the lab's photo method).
REPOSE_POSITIONS_RESPONSE = {"pooled": "angle_positions_deg", "left": "angle_positions_left_deg",
                             "right": "angle_positions_right_deg"}
REPOSE_MEASURES = {"image": REPOSE_RESPONSE, "positions": REPOSE_POSITIONS_RESPONSE}

#: Folder under the output folder that holds one folder per run.
RUNS_DIR = "runs"
BATCH_KEY_FILE = "batch_key.json"
BATCH_KEY_FORMAT = "gingercal.optimise_run.batch_key"


def parse_target(target: str, where: str = "--map") -> tuple[str, str]:
    """``(section, property)`` of a materials target.

    Accepts ``contacts.PAIR.PROP``, ``PAIR.PROP`` (a pair has a ``-``: ``particle-particle.restitution``),
    ``particle.PROP`` and ``walls.NAME.PROP``.
    """
    section, dot, prop = target.strip().rpartition(".")
    if not dot or not section or not prop:
        raise InputError(f"{where} target {target!r}: expected SECTION.PROPERTY, e.g. particle-particle.restitution")
    if "-" in section and not section.startswith("contacts."):
        section = "contacts." + section
    if section.startswith("contacts."):
        if prop not in CONTACT_PROPERTIES:
            raise InputError(f"{where} target {target!r}: contact properties are {', '.join(CONTACT_PROPERTIES)}")
    elif section == "particle" or section.startswith("walls."):
        if prop not in SOLID_PROPERTIES:
            raise InputError(f"{where} target {target!r}: solid properties are {', '.join(SOLID_PROPERTIES)}")
    else:
        raise InputError(f"{where} target {target!r}: section must be particle, walls.NAME or a contact pair "
                         "(contacts.A-B or A-B)")
    return section, prop


def factor_targets(factors: Sequence[str], mapping: Mapping[str, str] | None, design_path: Any = "design") -> dict[str, tuple[str, str]]:
    """Factor name -> ``(section, property)``: ``mapping`` over :data:`DEFAULT_MAP`; every factor must have one."""
    mapping = dict(mapping or {})
    extra = sorted(set(mapping) - set(factors))
    if extra:
        raise InputError(f"--map names factor(s) {', '.join(extra)} that {design_path} does not have "
                         f"(its factors: {', '.join(factors)})")
    out = {}
    for f in factors:
        t = mapping.get(f, DEFAULT_MAP.get(f))
        if t is None:
            raise InputError(f"{design_path}: factor {f!r} has no materials target; give --map {f}=SECTION.PROPERTY "
                             f"(defaults exist for {', '.join(DEFAULT_MAP)})")
        out[f] = parse_target(t)
    return out


@dataclass(frozen=True)
class SceneTask:
    """The picklable batch task: one run = the scene with the run's factor values in a copy of the materials.

    Paths are absolute so that a worker in any folder (or on another machine sharing the file system) finds them.

    Attributes
    ----------
    scene : str
    materials : str
        Base materials.toml.
    clump, population : str or None
        Exactly one.
    targets : tuple of (factor, section, property)
    response : str
        The scene observable that is the response (its per-run mean over ``repeats``).
    repeats : int
        Scene repeats inside one run (1: replicates are separate runs with their own seeds).
    scene_file : str or None
    options : tuple of (key, value)
        Scene options over the scene file's.
    """

    scene: str
    materials: str
    clump: str | None
    population: str | None
    targets: tuple
    response: str
    repeats: int = 1
    scene_file: str | None = None
    options: tuple = ()

    def materials_for(self, spec: RunSpec):
        """The base materials with the run's factor values set (each value's provenance names the run)."""
        base = read_materials(self.materials)
        ups = []
        for name, section, prop in self.targets:
            v = float(spec.params[name])
            ups.append(Update(section, prop, Value(v, "optimise run", f"design run {spec.run_id} factor {name}",
                                                   utc_now(), note=f"replicate {spec.replicate}, seed {spec.seed}")))
        try:
            new, _ = apply_updates(base, ups)
        except InputError as exc:
            raise InputError(f"run {spec.folder_name}: {exc}") from None
        return new

    def __call__(self, spec: RunSpec, folder: Path) -> dict:
        from gingercal.scenes.runner import simulate

        folder = Path(folder)
        mats = folder / "materials.toml"
        write_materials(mats, self.materials_for(spec))
        run = simulate(self.scene, folder / "simulation", mats, clump=self.clump, population=self.population,
                       repeats=self.repeats, seed=spec.seed, scene_file=self.scene_file, options=dict(self.options))
        means = {k: s.mean for k, s in run.summary.items()}
        resp = means.get(self.response, math.nan)
        return {"response": resp if math.isfinite(resp) else None, "response_name": self.response,
                "observables": {k: (v if math.isfinite(v) else None) for k, v in means.items()},
                "flags": run.flags, "params": dict(spec.params), "seed": spec.seed}


@dataclass
class OptimiseRun:
    """What ``optimise run`` did.

    Attributes
    ----------
    report : BatchReport
        Finished, skipped, retried and failed runs (folder names).
    responses : dict of str to dict
        run_id -> ``{"mean", "sd", "n"}`` over the replicates with a response (NaN-free).
    missing : dict of str to str
        run_id -> why its response cell was left empty (a failed or unfinished replicate; no replicate measured).
    notes : dict of str to str
        run_id -> replicates left out of its mean (a pile without a measurable flank).
    design_out : Path
        The design CSV with the response column filled.
    response_column, observable : str
    summary_path : Path
        ``DIR/optimise_run.json``.
    """

    report: BatchReport
    responses: dict
    missing: dict
    design_out: Path
    response_column: str
    observable: str
    runs: list = field(default_factory=list)
    summary_path: Path | None = None
    provenance: dict = field(default_factory=dict)
    notes: dict = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        r = self.report
        return {"format": FORMAT, "format_version": FORMAT_VERSION, "design_out": str(self.design_out),
                "response_column": self.response_column, "observable": self.observable,
                "responses": self.responses, "missing": self.missing, "notes": self.notes, "runs": self.runs,
                "finished": r.finished, "skipped": r.skipped, "retried": r.retried, "failed": r.failed,
                "wall_s": r.wall_s, "provenance": self.provenance}


def _batch_key(task: SceneTask) -> dict[str, Any]:
    """What every run of a batch folder shares besides its row: the inputs' hashes, scene, options, targets."""
    files = {k: sha256_file(getattr(task, k)) for k in ("materials", "clump", "population", "scene_file")
             if getattr(task, k) is not None}
    return {"format": BATCH_KEY_FORMAT, "format_version": 1, "scene": task.scene, "files_sha256": files,
            "targets": [list(t) for t in task.targets], "repeats": task.repeats,
            "options": {k: v for k, v in task.options}}


def _check_batch_key(root: Path, task: SceneTask) -> None:
    """Refuse a batch folder made with other inputs: its finished runs would be reused as if they were these."""
    key = _batch_key(task)
    path = root / BATCH_KEY_FILE
    if path.exists():
        old = read_json(path, BATCH_KEY_FORMAT)
        diff = [k for k in ("scene", "files_sha256", "targets", "repeats", "options")
                if to_jsonable(old.get(k)) != to_jsonable(key[k])]
        if diff:
            raise BatchError(f"{path}: this batch folder was run with other {', '.join(diff)} "
                             f"(found {[old.get(k) for k in diff]}, this run {[key[k] for k in diff]}); "
                             "use another --out folder")
    else:
        write_json(path, key)


def _response_column(table, design_path, response: str | None) -> str:
    declared = list((table.header or {}).get("responses", []))
    if response is None:
        if len(declared) != 1:
            raise InputError(f"{design_path}: header field 'responses' is {declared}; name the column to fill "
                             "with --response")
        response = declared[0]
    if response not in table.columns:
        raise InputError(f"{design_path}: no response column {response!r}; columns are {', '.join(table.columns)}")
    return response


def optimise_run(design: str | os.PathLike, out: str | os.PathLike, materials: str | os.PathLike,
                 scene: str | None = "repose", clump: str | os.PathLike | None = None,
                 population: str | os.PathLike | None = None, mapping: Mapping[str, str] | None = None,
                 replicates: int = 1, seed: int = 0, flank: str = "pooled", response: str | None = None,
                 scene_file: str | os.PathLike | None = None, options: Mapping[str, Any] | None = None,
                 workers: int | None = None, scheduler: str | None = None, cluster: str | None = None,
                 retries: int = 2, in_place: bool = False, progress: Callable[[str, str, int, int], None] | None = None,
                 task: SceneTask | None = None, measure: str = "image") -> OptimiseRun:
    """The ``gingercal optimise run`` step: simulate every design row (and replicate), fill the response column.

    Parameters
    ----------
    design : path
        A design CSV from ``gingercal optimise design``.
    out : path
        Output folder: ``runs/<run>/`` per run (``result.json``, ``materials.toml``, ``simulation/``), the filled
        design CSV (same file name; or the design itself with ``in_place``) and ``optimise_run.json``.
    materials : path
        Base materials.toml; each run's factor values are written into a copy.
    scene : str or None
        A scene of ``gingercal simulate`` (None: the scene file's); the response is repose's angle (image, ``flank``) or the scene's
        primary observable.
    mapping : mapping, optional
        Factor -> materials target (``particle-particle.restitution``), over :data:`DEFAULT_MAP`.
    replicates, seed : int
        Runs per row; seeds as :func:`~gingercal.doe.batch.specs_from_design` (base ``seed``).
    flank : str
        ``pooled`` (both flanks, default), ``left`` or ``right`` (repose only).
    measure : str
        Repose only: ``image`` (the rendered frontal view, as the lab's photo; default) or ``positions`` (the
        pile's surface profiles from the particle positions, over several azimuths).
    response : str, optional
        Response column; default the design's single declared response.
    workers, scheduler, cluster, retries
        As :func:`~gingercal.doe.batch.run_batch` (``workers=0``: in this process).
    progress : callable(folder, status, done, total), optional
    task : SceneTask, optional
        Use this task instead of building one (tests; a subclass must stay picklable for a pool).

    Returns
    -------
    OptimiseRun
        ``report.failed`` lists the runs that failed after their retries; the caller decides (the CLI exits with
        :class:`~gingercal.errors.BatchError`'s code). Whatever finished is in the CSV either way.
    """
    design_path = Path(design)
    d, table = read_design_csv(design_path)
    column = _response_column(table, design_path, response)
    names = [f.name for f in d.factors]
    built, scene, observable, targets = prepare_task(names, materials, scene, clump, population, mapping, flank,
                                                     scene_file, options, design_path, measure)
    task = built if task is None else task
    # a row's values must be valid material values before anything runs
    specs = specs_from_design(d, replicates, seed)
    for s in specs:
        if s.replicate == 1:
            task.materials_for(s)
    out = Path(out)
    design_out = design_path if in_place else out / design_path.name
    if not in_place and design_out.resolve() == design_path.resolve():
        raise InputError(f"--out {out}: the filled copy would overwrite {design_path}; use --in-place for that")
    root = out / RUNS_DIR
    _check_batch_key(root, task)
    report = run_batch(task, specs, root, retries=retries, scheduler=scheduler, cluster=cluster, workers=workers,
                       progress=progress)
    return _gather(design_path, design_out, column, observable, specs, root, report, scene, flank, replicates, seed,
                   targets, options, materials, clump, population, scene_file)


def prepare_task(names: Sequence[str], materials, scene: str | None, clump, population,
                 mapping: Mapping[str, str] | None, flank: str, scene_file, options: Mapping[str, Any] | None,
                 where: Any = "design", measure: str = "image") -> tuple[SceneTask, str, str, dict[str, tuple[str, str]]]:
    """Check a batch's inputs once and build its :class:`SceneTask`.

    Returns ``(task, scene, observable, targets)``: the scene name (from the scene file when ``scene`` is
    None), the observable that is the response (repose: the angle of ``flank``; else the scene's primary),
    and factor -> ``(section, property)``.

    Raises
    ------
    InputError
        On a bad flank, scene, missing file, both or neither of clump/population, or a factor without a target.
    """
    from gingercal.scenes.runner import get_scene, read_scene_file

    if flank not in REPOSE_RESPONSE:
        raise InputError(f"--flank {flank!r}: expected pooled, left or right")
    if measure not in REPOSE_MEASURES:
        raise InputError(f"--measure {measure!r}: expected image or positions")
    if scene is None:
        if scene_file is None:
            raise InputError("optimise run: name a scene (--scene repose) or give --scene-file")
        scene = read_scene_file(scene_file)[0]
    module, _ = get_scene(scene)
    if scene == "repose":
        observable = REPOSE_MEASURES[measure][flank]
    elif measure != "image":
        raise InputError(f"--measure {measure}: only the repose scene has a choice of measure")
    elif flank != "pooled":
        raise InputError(f"--flank {flank}: only the repose scene has flanks; {scene} gives {module.PRIMARY}")
    else:
        observable = module.PRIMARY
    if (clump is None) == (population is None):
        raise InputError("optimise run: give exactly one of --clump and --population")
    for p, what in ((materials, "--materials"), (clump, "--clump"), (population, "--population"),
                    (scene_file, "--scene-file")):
        if p is not None and not Path(p).is_file():
            raise InputError(f"{what} {p}: file not found")
    targets = factor_targets(names, mapping, where)
    read_materials(materials)  # a bad base file fails here, once, not in every run
    ab = lambda p: str(Path(p).resolve()) if p is not None else None  # noqa: E731
    task = SceneTask(scene, ab(materials), ab(clump), ab(population),
                     tuple((f, s, p) for f, (s, p) in targets.items()), observable, 1, ab(scene_file),
                     tuple(sorted((options or {}).items())))
    return task, scene, observable, targets


def _gather(design_path, design_out, column, observable, specs, root, report, scene, flank, replicates, seed,
            targets, options, materials, clump, population, scene_file) -> OptimiseRun:
    """Collect the finished runs into the response column, the run table and ``optimise_run.json``."""
    out = root.parent
    vals: dict[str, list[float]] = {r: [] for r in dict.fromkeys(s.run_id for s in specs)}
    missing: dict[str, str] = {}
    unmeasured: dict[str, list[str]] = {}
    runs = []
    for s in specs:
        doc = finished_result(root / s.folder_name, s)
        # from the stored observables, not the stored response: a rerun may choose another flank
        resp = doc["result"].get("observables", {}).get(observable) if doc is not None else None
        runs.append({"run": s.folder_name, "run_id": s.run_id, "replicate": s.replicate, "seed": s.seed,
                     "params": dict(s.params), "status": ("failed" if s.folder_name in report.failed else
                                                          "skipped" if s.folder_name in report.skipped else
                                                          "finished" if doc is not None else "missing"),
                     "response": resp, "attempts": doc.get("attempts") if doc else None,
                     "flags": doc["result"].get("flags", {}) if doc else {},
                     "error": report.failed.get(s.folder_name)})
        if doc is None:
            missing[s.run_id] = f"{s.folder_name}: {report.failed.get(s.folder_name, 'not finished')}"
        elif resp is None:
            # a pile with no measurable flank is an outcome of the run, not a failure: the row's other
            # replicates still give its response; alone it leaves the cell empty
            unmeasured.setdefault(s.run_id, []).append(
                f"{s.folder_name}: no {observable} ({'; '.join(doc['result'].get('flags', {})) or 'NaN'})")
        else:
            vals[s.run_id].append(float(resp))
    responses = {}
    notes: dict[str, str] = {}
    for rid, v in vals.items():
        if rid in missing:
            continue  # a row with a failed or unfinished replicate gets no cell: never a silently partial mean
        if not v:
            missing[rid] = "; ".join(unmeasured[rid])
            continue
        responses[rid] = {"mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1)) if len(v) > 1 else math.nan,
                          "n": len(v)}
        if rid in unmeasured:
            notes[rid] = (f"mean of {len(v)} of {len(v) + len(unmeasured[rid])} replicates; "
                          + "; ".join(unmeasured[rid]))
    prov = provenance("optimise run", {"design": design_path, "materials": materials,
                                       **({"clump": clump} if clump else {"population": population}),
                                       **({"scene_file": scene_file} if scene_file else {})},
                      {"scene": scene, "observable": observable, "flank": flank, "replicates": replicates,
                       "seed": seed, "map": {f: f"{s}.{p}" for f, (s, p) in targets.items()},
                       "options": dict(options or {}), "runs_folder": str(root)})
    log.info("optimise run %s: %d finished, %d skipped, %d failed; %d responses", design_path, len(report.finished),
             len(report.skipped), len(report.failed), len(responses))
    fill_responses(design_path, design_out, {column: {r: v["mean"] for r, v in responses.items()}}, prov)
    res = OptimiseRun(report, responses, missing, design_out, column, observable, runs, out / "optimise_run.json", prov,
                      notes)
    write_json(res.summary_path, res.to_json())
    return res


__all__ = ["DEFAULT_MAP", "FORMAT", "OptimiseRun", "REPOSE_RESPONSE", "SceneTask", "factor_targets",
           "optimise_run", "parse_target"]
