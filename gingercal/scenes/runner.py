"""Run a bench scene over many repeats: scene files, per-repeat resume, statistics and the result file."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from gingercal.bench.stats import t_interval
from gingercal.dem.output import write_spheres_vtk, write_walls_vtk
from gingercal.dem.settings import EngineSettings, settings_from_mapping
from gingercal.errors import FileFormatError, InputError
from gingercal.io.atomic import read_json, write_json
from gingercal.io.clump import read_clump, read_population
from gingercal.io.materials import read_materials
from gingercal.io.provenance import provenance
from gingercal.io.toml_file import read_toml
from gingercal.scenes import custom, drop, repose, roll, tilt
from gingercal.scenes import pp_roll, pp_tilt, two_incline
from gingercal.scenes.custom_schema import TABLES as CUSTOM_TABLES, tables_from_file
from gingercal.scenes.base import (
    ROLLING_CONVENTIONS, Piece, Progress, RepeatResult, SceneMaterials, options_from_mapping, pieces_from,
    repeat_rng, scene_materials,
)

log = logging.getLogger(__name__)

FORMAT = "gingercal.simulation"
FORMAT_VERSION = 1
REPEAT_FORMAT = "gingercal.simulation.repeat"
SCENE_FILE_FORMAT = "gingercal.scene"

#: Scene name -> (module, options class).  Each module has NAME, TITLE, OBSERVABLES, PRIMARY, MEASURED, run_repeat.
SCENES: dict[str, tuple[ModuleType, type]] = {
    "drop": (drop, drop.DropOptions),
    "tilt": (tilt, tilt.TiltOptions),
    "roll": (roll, roll.RollOptions),
    "repose": (repose, repose.ReposeOptions),
    "custom": (custom, custom.CustomOptions),
    "two-incline": (two_incline, two_incline.TwoInclineOptions),
    "pp-tilt": (pp_tilt, pp_tilt.PpTiltOptions),
    "pp-roll": (pp_roll, pp_roll.PpRollOptions),
}


def get_scene(name: str) -> tuple[ModuleType, type]:
    """The module and options class of scene ``name``, or an InputError listing the scenes there are."""
    try:
        return SCENES[name]
    except KeyError:
        raise InputError(f"unknown scene {name!r}; scenes are: {', '.join(SCENES)}") from None


@dataclass(frozen=True)
class ObservableSummary:
    """Statistics of one observable over the repeats where it was measured (finite values).

    ``per_repeat`` keeps NaN for repeats without a value; ``n`` counts the finite ones; ``ci95`` is the
    t-interval of the mean (NaN for n < 2).
    """

    name: str
    unit: str
    description: str
    per_repeat: tuple
    n: int
    mean: float
    sd: float
    ci95: tuple

    def to_json(self) -> dict[str, Any]:
        return {"unit": self.unit, "description": self.description, "n": self.n, "mean": self.mean, "sd": self.sd,
                "ci95": list(self.ci95), "per_repeat": list(self.per_repeat)}


def summarise(repeats: Sequence[RepeatResult], observables: Mapping[str, tuple[str, str]]) -> dict[str, ObservableSummary]:
    """Mean, SD (ddof 1) and 95 % t-interval of every observable over ``repeats``."""
    out = {}
    for name, (unit, desc) in observables.items():
        vals = np.array([r.observables.get(name, math.nan) for r in repeats], dtype=np.float64)
        ok = vals[np.isfinite(vals)]
        mean = float(ok.mean()) if ok.size else math.nan
        sd = float(ok.std(ddof=1)) if ok.size > 1 else math.nan
        out[name] = ObservableSummary(name, unit, desc, tuple(float(v) for v in vals), int(ok.size), mean, sd,
                                      t_interval(ok))
    return out


@dataclass(frozen=True)
class SceneRun:
    """A finished scene run (format ``gingercal.simulation``, see docs/formats.md).

    Attributes
    ----------
    scene, title : str
    options : dataclass
        The scene's options after defaults.
    engine : EngineSettings
        As given (the per-repeat time step is in each repeat's ``info``).
    seed : int
    repeats : list of RepeatResult
    summary : dict of str to ObservableSummary
    materials : dict
        Solids and pairs used (after overrides).
    primary, measured : str
        The observable that gives the apparent parameter, and the bench quantity.
    resumed : int
        How many repeats were read back from an earlier run instead of computed.
    out : Path or None
    provenance : dict
    """

    scene: str
    title: str
    options: Any
    engine: EngineSettings
    seed: int
    repeats: list
    summary: dict
    materials: dict
    primary: str
    measured: str
    resumed: int = 0
    out: Path | None = None
    provenance: dict = field(default_factory=dict)

    @property
    def flags(self) -> dict[str, int]:
        """Flag text -> number of repeats that carry it."""
        out: dict[str, int] = {}
        for r in self.repeats:
            for f in r.flags:
                out[f] = out.get(f, 0) + 1
        return out

    def to_json(self) -> dict[str, Any]:
        steps = [r.info.get("time_step") for r in self.repeats if r.info.get("time_step")]
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "scene": self.scene,
            "title": self.title,
            "geometry": self.options.geometry(),
            "options": dataclasses.asdict(self.options),
            "seed": self.seed,
            "n_repeats": len(self.repeats),
            "primary_observable": self.primary,
            "measured_observable": self.measured,
            "observables": {k: s.to_json() for k, s in self.summary.items()},
            "repeats": [r.to_json() for r in self.repeats],
            "flags": self.flags,
            "engine": {
                "settings": self.engine.to_dict(),
                "time_step": {"min": min(steps) if steps else None, "max": max(steps) if steps else None,
                              "rule": "min(time_step_fraction x Rayleigh step of the smallest sphere, Hertz contact "
                                      "time of the largest sphere at the scene's impact speed / 100), unless "
                                      "time_step is set"},
                "rolling_model": self.engine.rolling_model,
                "rolling_convention": ROLLING_CONVENTIONS[self.engine.rolling_model],
            },
            "materials": self.materials,
            "resumed_repeats": self.resumed,
            "units": "SI (m, s, J); names ending in _deg are degrees",
            "provenance": self.provenance,
        }


def read_scene_file(path: str | os.PathLike) -> tuple[str, dict, EngineSettings]:
    """Read a scene file (TOML): ``format``, ``format_version``, ``scene``, optional ``[options]`` and ``[engine]``.

    With ``scene = "custom"`` the file also carries ``[[walls]]``, ``[[insert]]``, ``[stop]`` and
    ``[output]`` (docs/scene-file.md): they are checked here and returned among the options.

    Returns
    -------
    (scene name, options mapping, engine settings)

    Raises
    ------
    FileFormatError
        Missing file, bad TOML, wrong format, unknown key (options are checked by the scene).
    """
    path = Path(path)
    doc = read_toml(path)
    if doc.get("format") != SCENE_FILE_FORMAT:
        raise FileFormatError(f"{path}: field 'format' is {doc.get('format')!r}, expected {SCENE_FILE_FORMAT!r}")
    if doc.get("format_version") != 1:
        raise FileFormatError(f"{path}: field 'format_version' is {doc.get('format_version')!r}, expected 1")
    custom_file = doc.get("scene") == "custom"
    allowed = ["format", "format_version", "scene", "options", "engine"] + (list(CUSTOM_TABLES) if custom_file else [])
    extra = set(doc) - set(allowed)
    if extra:
        hint = " (walls, insert, stop and output only with scene = \"custom\")" if extra & set(CUSTOM_TABLES) else ""
        raise FileFormatError(f"{path}: unknown key(s) {', '.join(sorted(extra))}; allowed: {', '.join(allowed)}{hint}")
    if not isinstance(doc.get("scene"), str):
        raise FileFormatError(f"{path}: field 'scene' must name a scene ({', '.join(SCENES)})")
    for k in ("options", "engine"):
        if k in doc and not isinstance(doc[k], dict):
            raise FileFormatError(f"{path}: field '{k}' must be a table")
    engine = settings_from_mapping(doc.get("engine", {}), path)
    options = dict(doc.get("options", {}))
    if custom_file:  # the generic scene's tables (docs/scene-file.md), checked here so errors name the file
        options.update(tables_from_file(doc, path))
    return doc["scene"], options, engine


def _run_key(scene: str, options: Any, engine: EngineSettings, mats: SceneMaterials, pieces: Sequence[Piece],
             seed: int) -> str:
    # Everything that determines a repeat's outcome; a finished repeat is reused only under the same key.
    doc = {"scene": scene, "options": dataclasses.asdict(options), "engine": engine.to_dict(),
           "materials": mats.describe(), "seed": int(seed),
           "pieces": [[p.name, p.template.centres.tolist(), p.template.radii.tolist(), p.template.mass,
                       p.template.inertia.tolist()] for p in pieces]}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=float).encode()).hexdigest()


def run_scene(scene: str, pieces: Any, mats: SceneMaterials, options: Any = None, engine: EngineSettings | None = None,
              repeats: int = 10, seed: int = 0, progress: Progress | None = None, out: str | os.PathLike | None = None,
              snapshot_every: float | None = None, provenance_block: dict | None = None) -> SceneRun:
    """Run ``repeats`` repeats of ``scene``; with ``out``, each finished repeat is saved and reused on a rerun.

    Parameters
    ----------
    scene : str
        ``drop``, ``tilt``, ``roll`` or ``repose``.
    pieces : Clump, Population, ClumpTemplate, Piece or list
        Repeat i uses piece i mod (number of pieces).
    mats : SceneMaterials
    options : the scene's options dataclass, a mapping of its fields, or None (defaults)
    engine : EngineSettings or None
    repeats, seed : int
        Repeat i draws its orientation from ``numpy.random.default_rng([seed, i])``.
    progress : callable(dict) or None
        Live progress (``repeat``, ``phase``, ``time``, ``steps_per_s``, ``kinetic_energy``) and, after
        each repeat, ``{"event": "repeat_done", "repeat", "resumed"}``.
    out : path or None
        Folder: ``repeats/repeat_NNNN.json`` per finished repeat (atomic), ``vtk/`` snapshots.
    snapshot_every : float or None, s
        ParaView snapshots (legacy VTK spheres and walls) of every repeat at this simulated interval.
    """
    module, cls = get_scene(scene)
    if options is None or isinstance(options, Mapping):
        options = options_from_mapping(cls, options, f"{scene} scene options")
    elif not isinstance(options, cls):
        raise InputError(f"{scene} scene: options must be {cls.__name__}, found {type(options).__name__}")
    engine = engine or EngineSettings()
    plist = pieces_from(pieces)
    if not (isinstance(repeats, int) and repeats >= 1):
        raise InputError(f"repeats: found {repeats!r}, expected an integer >= 1")
    if snapshot_every is not None and not (snapshot_every > 0):
        raise InputError(f"snapshot interval: found {snapshot_every!r}, expected > 0 s")
    key = _run_key(scene, options, engine, mats, plist, seed)
    out_path = Path(out) if out is not None else None
    results: list[RepeatResult] = []
    resumed = 0
    for i in range(repeats):
        done = _load_repeat(out_path, i, key) if out_path is not None else None
        was_resumed = done is not None
        if done is None:
            snap = None
            if out_path is not None and snapshot_every is not None:
                snap = _snapshotter(out_path / "vtk" / f"repeat_{i:04d}")
            if getattr(module, "ALL_PIECES", False):
                ck = out_path / "checkpoints" / key[:16] if out_path is not None else None
                done = module.run_repeat(plist, mats, options, engine, repeat_rng(seed, i), i, progress, snap,
                                         snapshot_every, out_dir=out_path, checkpoint_dir=ck)
            else:
                done = module.run_repeat(plist[i % len(plist)], mats, options, engine, repeat_rng(seed, i), i,
                                         progress, snap, snapshot_every)
            if out_path is not None:
                write_json(out_path / "repeats" / f"repeat_{i:04d}.json",
                           {"format": REPEAT_FORMAT, "format_version": FORMAT_VERSION, "run_key": key,
                            "scene": scene, "result": done.to_json()})
        else:
            resumed += 1
        results.append(done)
        if progress is not None:
            progress({"event": "repeat_done", "repeat": i, "resumed": was_resumed})
    return SceneRun(scene, module.TITLE, options, engine, int(seed), results, summarise(results, module.OBSERVABLES),
                    mats.describe(), module.PRIMARY, module.MEASURED, resumed, out_path, provenance_block or {})


def _load_repeat(out: Path, i: int, key: str) -> RepeatResult | None:
    path = out / "repeats" / f"repeat_{i:04d}.json"
    if not path.exists():
        return None
    d = read_json(path, expected_format=REPEAT_FORMAT)
    if d.get("run_key") != key:
        raise InputError(f"{path}: made by a run with other inputs (run key {str(d.get('run_key'))[:12]}..., this "
                         f"run {key[:12]}...); use another --out folder or remove {out / 'repeats'}")
    try:
        return RepeatResult.from_json(d["result"])
    except (KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: field 'result' is malformed ({exc})") from None


def _snapshotter(folder: Path) -> Callable:
    count = [0]

    def snap(sim) -> None:
        write_spheres_vtk(folder / f"spheres_{count[0]:05d}.vtk", sim)
        write_walls_vtk(folder / f"walls_{count[0]:05d}.vtk", sim)
        count[0] += 1

    return snap


def simulate(scene: str | None, out: str | os.PathLike, materials: str | os.PathLike, clump: str | os.PathLike | None = None,
             population: str | os.PathLike | None = None, repeats: int = 10, seed: int = 0,
             scene_file: str | os.PathLike | None = None, options: Mapping[str, Any] | None = None,
             overrides: Mapping[str, float] | None = None, snapshot_every: float | None = None,
             progress: Progress | None = None) -> SceneRun:
    """The ``gingercal simulate`` step: read the inputs, run (resuming), write ``out/result.json``.

    Parameters
    ----------
    scene : str or None
        Scene name; None takes it from ``scene_file``.
    out : path
        Output folder (created): ``result.json``, ``repeats/``, ``vtk/``.
    materials : path
        materials.toml; the particle-steel pair drives the steel scenes.
    clump, population : path
        Exactly one: a ``*.clump.json`` or a population file.
    scene_file : path, optional
        TOML with ``scene``, ``[options]`` and ``[engine]`` (docs/simulate.md).
    options : mapping, optional
        Scene options overriding the scene file's.
    overrides : mapping, optional
        Particle-steel ``restitution`` / ``sliding_friction`` / ``rolling_friction`` to use instead of the file's.
    """
    if (clump is None) == (population is None):
        raise InputError("simulate: give exactly one of --clump and --population")
    engine = EngineSettings()
    opts: dict[str, Any] = {}
    inputs: dict[str, Any] = {"materials": materials}
    if scene_file is not None:
        file_scene, opts, engine = read_scene_file(scene_file)
        inputs["scene_file"] = scene_file
        if scene is not None and scene != file_scene:
            raise InputError(f"{scene_file}: field 'scene' is {file_scene!r}, but the command asked for {scene!r}")
        scene = file_scene
    if scene is None:
        raise InputError("simulate: name a scene or give --scene-file")
    get_scene(scene)
    opts.update(options or {})
    if clump is not None:
        pieces: Any = read_clump(clump)
        inputs["clump"] = clump
    else:
        pieces = read_population(population)
        inputs["population"] = population
    mats = scene_materials(read_materials(materials), overrides)
    params = {"scene": scene, "repeats": repeats, "seed": seed, "options": opts, "engine": engine.to_dict(),
              "overrides": dict(overrides or {}), "snapshot_every": snapshot_every}
    prov = provenance(f"simulate {scene}", inputs, params)
    run = run_scene(scene, pieces, mats, opts, engine, repeats, seed, progress, out, snapshot_every, prov)
    write_json(Path(out) / "result.json", run.to_json())
    return run


__all__ = ["FORMAT", "FORMAT_VERSION", "SCENES", "ObservableSummary", "SceneRun", "get_scene", "read_scene_file",
           "run_scene", "simulate", "summarise"]
