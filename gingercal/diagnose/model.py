"""Model points and their simulation: one batch run = one observation simulated at one model point.

A *model point* is the baseline model with, optionally, one effect of the library switched on at a
value, and the re-fitted calibrated parameters at given values.  Runs go through the batch runner of
``gingercal optimise`` (local pool or Dask, atomic results, resume); a run's folder is named by the hash
of everything that determines its outcome, so an identical run is never made twice — across the
points of one diagnosis and across diagnoses that share a cache folder.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from gingercal.diagnose.effects import LIBRARY, RunContext
from gingercal.diagnose.study import Observation, Study
from gingercal.doe.batch import RunSpec, run_batch
from gingercal.errors import BatchError, InputError

#: Contact properties the diagnosis can re-fit.
REFIT_PROPERTIES = ("restitution", "sliding_friction", "rolling_friction")

#: Physical bounds of the re-fitted properties.
PROPERTY_BOUNDS = {"restitution": (0.02, 0.98), "sliding_friction": (0.0, 3.0), "rolling_friction": (0.0, 3.0)}


@dataclass(frozen=True)
class Point:
    """A model point: ``effect`` at ``value`` (None: the baseline) and the re-fitted parameters ``theta``."""

    label: str
    effect: str | None = None
    value: float | None = None
    theta: tuple = ()

    def params(self) -> dict[str, float]:
        d = {f"theta.{k}": float(v) for k, v in self.theta}
        if self.effect is not None:
            d[f"effect.{self.effect}"] = float(self.value)  # type: ignore[arg-type]
        return d

    def to_json(self) -> dict[str, Any]:
        return {"label": self.label, "effect": self.effect, "value": self.value, "theta": dict(self.theta)}


@dataclass(frozen=True)
class ModelSpec:
    """The baseline model of a study in picklable form (absolute paths).

    ``engine`` is the baseline engine table as sorted (key, value) pairs.
    """

    materials: str
    wall: str
    clump: str | None
    population: str | None
    mesh: str | None
    mesh_units: str
    engine: tuple
    reference_speed: float
    cache: str

    @classmethod
    def of(cls, study: Study, cache: str | Path) -> "ModelSpec":
        eng = tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in study.engine.items()))
        return cls(str(study.materials), study.wall, None if study.clump is None else str(study.clump),
                   None if study.population is None else str(study.population),
                   None if study.mesh is None else str(study.mesh), study.mesh_units, eng, float(study.reference_speed),
                   str(Path(cache).resolve()))

    def identity(self) -> dict[str, Any]:
        """What determines results (file contents by hash, not paths; not the cache folder)."""
        from gingercal.io.provenance import sha256_file

        return {"materials": sha256_file(self.materials), "wall": self.wall,
                "clump": self.clump and sha256_file(self.clump), "population": self.population and sha256_file(self.population),
                "mesh": self.mesh and sha256_file(self.mesh), "mesh_units": self.mesh_units,
                "engine": [list(x) for x in self.engine], "reference_speed": self.reference_speed}


@functools.lru_cache(maxsize=8)
def _materials(path: str, mtime: float):
    from gingercal.io.materials import read_materials

    return read_materials(path)


@functools.lru_cache(maxsize=8)
def _pieces(clump: str | None, population: str | None, mtime: float) -> tuple:
    from gingercal.io.clump import read_clump, read_population
    from gingercal.scenes.base import pieces_from

    return tuple(pieces_from(read_clump(clump) if clump is not None else read_population(population)))


def pair_key(materials, pair: str) -> tuple[int, int]:
    """Material ids of ``"particle-steel"``-style pair names (material 0 the particle, walls in file order)."""
    keys = ["particle"] + list(materials.walls)
    parts = pair.split("-")
    if len(parts) != 2 or any(p not in keys for p in parts):
        raise InputError(f"re-fit parameter pair {pair!r}: expected particle-<wall> or particle-particle, with walls "
                         f"{', '.join(materials.walls) or 'none'}")
    a, b = (keys.index(p) for p in parts)
    return (min(a, b), max(a, b))


def calibrated_theta(study: Study) -> dict[str, float]:
    """The calibrated value of every re-fit parameter of ``study`` (from its materials file)."""
    mat = _materials(str(study.materials), Path(study.materials).stat().st_mtime)
    out = {}
    for name in study.refit:
        pair, prop = name.split(".")
        if prop not in REFIT_PROPERTIES:
            raise InputError(f"re-fit parameter {name!r}: property must be one of {', '.join(REFIT_PROPERTIES)}")
        pair_key(mat, pair)
        c = mat.contacts.get(pair)
        if c is None:
            raise InputError(f"re-fit parameter {name!r}: the materials file has no contact {pair!r}")
        out[name] = float(getattr(c, prop).value)
    return out


def refit_prior_sd(study: Study) -> dict[str, tuple[float, str]]:
    """The prior SD of every re-fit parameter and where it comes from.

    The calibration CI of the parameter: the study's ``refit_ci95`` if it names one, else the ``ci95`` the
    materials file records for the value (``gingercal calibrate`` writes it: the CI of the bench test that set
    it), giving SD = half-width / 1.96; else the flat ``refit_prior`` fraction of the calibrated value.

    Returns
    -------
    dict
        ``{name: (sd in the parameter's unit, source)}``.
    """
    mat = _materials(str(study.materials), Path(study.materials).stat().st_mtime)
    theta = calibrated_theta(study)
    out = {}
    for name, v in theta.items():
        pair, prop = name.split(".")
        ci = study.refit_ci95.get(name)
        src = "study refit_ci95"
        if ci is None:
            ci = getattr(mat.contacts[pair], prop).ci95
            src = "materials ci95"
        if ci is not None:
            out[name] = (max((float(ci[1]) - float(ci[0])) / (2 * 1.959964), 1e-6), src)
        else:
            out[name] = (max(study.refit_prior * abs(v), 1e-3), f"flat refit_prior {study.refit_prior:g}")
    return out


def build_context(spec: ModelSpec, obs: tuple, point: Point, repeats: int, seed: int) -> RunContext:
    """The run context of observation ``obs`` = (name, scene, options items, observable) at ``point``."""
    from gingercal.dem.contact_params import MaterialTable
    from gingercal.dem.settings import settings_from_mapping
    from gingercal.scenes.base import scene_materials

    mat = _materials(spec.materials, Path(spec.materials).stat().st_mtime)
    mats = scene_materials(mat, wall=spec.wall)
    if point.theta:
        pairs = dict(mats.table.pairs)
        for name, v in point.theta:
            pair, prop = name.split(".")
            key = pair_key(mat, pair)
            pairs[key] = dataclasses.replace(pairs[key], **{prop: float(v)})
        mats = dataclasses.replace(mats, table=MaterialTable(mats.table.solids, pairs))
    shape = spec.clump or spec.population
    pieces = list(_pieces(spec.clump, spec.population, Path(shape).stat().st_mtime))
    engine = settings_from_mapping({k: (list(v) if isinstance(v, tuple) else v) for k, v in spec.engine})
    ctx = RunContext(obs[1], dict(obs[2]), pieces, mats, engine, int(repeats), int(seed),
                     None if spec.mesh is None else Path(spec.mesh), spec.mesh_units, Path(spec.cache),
                     spec.reference_speed, float(mat.particle.density.value))
    if point.effect is not None:
        LIBRARY[point.effect].apply(ctx, float(point.value))  # type: ignore[arg-type]
    return ctx


def simulate_observation(spec: ModelSpec, obs: tuple, point: Point, repeats: int, seed: int) -> dict[str, Any]:
    """Run observation ``obs`` at ``point``: the observable per repeat, flags and cost."""
    from gingercal.scenes.runner import get_scene, run_scene

    ctx = build_context(spec, obs, point, repeats, seed)
    run = run_scene(ctx.scene, ctx.pieces, ctx.mats, ctx.options, ctx.engine, ctx.repeats, ctx.seed)

    def column(name: str) -> list:
        vals = [r.observables.get(name, math.nan) for r in run.repeats]
        return [v if math.isfinite(v) else None for v in vals]

    parts = getattr(get_scene(ctx.scene)[0], "PARTS", {})
    return {"values": column(obs[3]), "parts": {k: column(k) for k in parts if k != obs[3]}, "flags": run.flags,
            "wall_s": float(sum(r.info.get("wall_seconds", 0.0) for r in run.repeats)),
            "simulations": len(run.repeats), "spheres": int(max(p.n_spheres for p in ctx.pieces))}


@dataclass(frozen=True)
class ObservationTask:
    """Picklable batch task: run ``params['obs']`` of ``observations`` at the point the params describe."""

    spec: ModelSpec
    observations: tuple
    repeats: tuple   # per observation

    def __call__(self, run: RunSpec, folder: Path) -> dict[str, Any]:
        p = dict(run.params)
        i = int(p.pop("obs"))
        obs = self.observations[i]
        effect = value = None
        theta = []
        for k, v in p.items():
            kind, name = k.split(".", 1)
            if kind == "effect":
                effect, value = name, v
            else:
                theta.append((name, v))
        out = simulate_observation(self.spec, obs, Point(run.run_id, effect, value, tuple(sorted(theta))),
                                   self.repeats[i], run.seed)
        out["observation"] = obs[0]
        return out


def observation_key(o: Observation) -> tuple:
    """The picklable (name, scene, options items, observable) of an observation."""
    return (o.name, o.scene, tuple(sorted(o.options.items())), o.observable)


def observation_seed(seed: int, name: str) -> int:
    """The scene seed of observation ``name`` in a study seeded ``seed``.

    Each observation gets a stream of its own, so the simulation errors of different observations'
    means are independent (the gap test's chi-square assumes it; with one seed for all, drops from
    two heights shared their orientations and their errors correlated at r = 0.99).  The seed does
    not depend on the model point: every point sees the same orientations (common random numbers),
    which the finite differences and the candidates' comparisons need.
    """
    return int(seed) * 2 ** 32 + zlib.crc32(name.encode("utf-8"))


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", s)[:48]


class Evaluator:
    """Simulates observations at model points through the batch runner, never running the same run twice.

    Parameters
    ----------
    spec : ModelSpec
    observations : sequence of Observation
    repeats : int or sequence of int
        Simulation repeats per point: one for all observations, or one per observation.
    seed : int
    root : path
        The run cache (one folder per run, named by its content hash).
    scheduler, cluster, workers : passed to the batch runner (local pool by default; Dask when given).
    progress : callable(str, str, int, int) or None
        The batch runner's per-run progress.
    """

    def __init__(self, spec: ModelSpec, observations: Sequence[Observation], repeats: int | Sequence[int], seed: int,
                 root: str | Path, scheduler: str | None = None, cluster: str | None = None,
                 workers: int | None = None, progress: Callable | None = None) -> None:
        from gingercal import __version__

        self.spec = spec
        self.observations = list(observations)
        self.keys = tuple(observation_key(o) for o in self.observations)
        reps = [repeats] * len(self.observations) if isinstance(repeats, (int, np.integer)) else list(repeats)
        if len(reps) != len(self.observations):
            raise ValueError(f"Evaluator: {len(reps)} repeat counts for {len(self.observations)} observations")
        self.repeats = tuple(int(r) for r in reps)
        self.seed = int(seed)
        self.root = Path(root)
        self.batch_opts = {"scheduler": scheduler, "cluster": cluster, "workers": workers}
        self.progress = progress
        self._identity = json.dumps({"version": __version__, "model": spec.identity()}, sort_keys=True)
        self.simulations = 0       # scene repeats run now
        self.reused = 0            # scene repeats read back from the cache
        self.wall_s = 0.0
        #: {(point label, observation name): {observable: per-repeat values}}: the scene's parts (``PARTS``) of
        #: each run, which localise a gap within the test (a pile's flanks and halves of its band)
        self.parts: dict[tuple[str, str], dict[str, np.ndarray]] = {}

    def _spec(self, i: int, point: Point, repeats: int, seed: int) -> RunSpec:
        params = {"obs": float(i), **point.params()}
        sd = observation_seed(seed, self.keys[i][0])
        h = hashlib.sha256((self._identity + json.dumps([self.keys[i], params, repeats, sd], sort_keys=True,
                                                        default=str)).encode()).hexdigest()[:16]
        return RunSpec(f"{_slug(self.keys[i][0])}.{_slug(point.label)}.{h}", params, sd)

    def run(self, points: Sequence[Point], observations: Sequence[int] | None = None, repeats: int | None = None,
            seed: int | None = None) -> dict[tuple[str, str], np.ndarray]:
        """{(point label, observation name): per-repeat values (NaN where not measurable)} for every pair.

        ``repeats`` overrides every observation's repeats."""
        reps = self.repeats if repeats is None else (int(repeats),) * len(self.observations)
        sd = self.seed if seed is None else int(seed)
        idx = range(len(self.observations)) if observations is None else observations
        task = ObservationTask(self.spec, self.keys, reps)
        specs, where = [], {}
        for p in points:
            for i in idx:
                s = self._spec(i, p, reps[i], sd)
                if s.folder_name not in where:
                    specs.append(s)
                where[(p.label, self.keys[i][0])] = s.folder_name
        report = run_batch(task, specs, self.root, retries=1, progress=self.progress, **self.batch_opts)
        if report.failed:
            name, err = next(iter(report.failed.items()))
            raise BatchError(f"diagnose: {len(report.failed)} simulation run(s) failed, e.g. {name}: {err}")
        self.simulations += sum(int(report.results[n]["simulations"]) for n in report.finished)
        self.reused += sum(int(report.results[n]["simulations"]) for n in report.skipped)
        self.wall_s += report.wall_s
        out = {}
        for key, name in where.items():
            out[key] = _array(report.results[name]["values"])
            self.parts[key] = {k: _array(v) for k, v in report.results[name].get("parts", {}).items()}
        return out


def _array(vals: Sequence) -> np.ndarray:
    return np.array([math.nan if v is None else float(v) for v in vals], dtype=np.float64)


__all__ = ["Evaluator", "ModelSpec", "ObservationTask", "Point", "PROPERTY_BOUNDS", "REFIT_PROPERTIES",
           "build_context", "calibrated_theta", "refit_prior_sd", "observation_key", "observation_seed", "pair_key",
           "simulate_observation"]
