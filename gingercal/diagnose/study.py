"""The study file of ``gingercal diagnose``: the calibrated model and the observations it is judged against.

A study (TOML, format ``gingercal.study``) names the calibrated materials, the shape (a clump or a
population, optionally the scan mesh for the resolution effect) and a list of observations.  Each
observation is a scene with its options, the observable, the measured data (repeats, a bench CSV
column, or a published mean/SD/n) and a role: ``calibration`` (used to re-fit) or ``holdout``
(predicted, never fitted).  See docs/diagnose.md for the schema.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gingercal.errors import FileFormatError, InputError
from gingercal.io.toml_file import read_toml

FORMAT = "gingercal.study"
FORMAT_VERSION = 1
ROLES = ("calibration", "holdout")

#: Parameters the diagnosis may re-fit by default: the particle-steel contact (what the bench tests calibrated).
DEFAULT_REFIT = ("particle-steel.restitution", "particle-steel.sliding_friction", "particle-steel.rolling_friction")

#: Column-name suffix -> factor to the SI unit of the scene observables.
UNIT_SUFFIXES = {"_mm": 1.0e-3, "_m": 1.0, "_deg": 1.0, "_s": 1.0}

_TOP = {"format", "format_version", "title", "materials", "clump", "population", "mesh", "mesh_units", "wall",
        "engine", "simulation", "observation"}
_SIM = {"repeats", "seed", "refit", "refit_prior", "refit_ci95", "reference_speed"}
_OBS = {"name", "scene", "observable", "role", "spread", "statistic", "threshold", "repeats", "options", "data",
        "note"}
STATISTICS = ("mean", "median", "fraction")
_DATA = {"values", "csv", "column", "scale", "mean", "sd", "n", "measurement_sd", "repose_image", "parts"}

#: Observable of the repose scene -> how a ``gingercal repose-image`` JSON record gives it (a key, or half and key).
REPOSE_IMAGE_FIELDS = {"angle_image_deg": ("mean_deg",), "angle_image_left_deg": ("left_deg",),
                       "angle_image_right_deg": ("right_deg",), "angle_image_lower_deg": ("halves", "lower", "mean_deg"),
                       "angle_image_upper_deg": ("halves", "upper", "mean_deg")}


@dataclass(frozen=True)
class Measured:
    """The bench data of one observation, in the observable's SI unit.

    Attributes
    ----------
    values : (n,) float64 or None
        The repeats, when the bench gave them.
    mean, sd : float
    n : int
    source : str
        Where the numbers came from (file and column, or "published summary").
    noise_sd : float
        The measurement's own noise (instrument, reading), SD per repeat in the same unit; the simulated
        spread is compared with the measured one after adding it (0: not stated).
    parts : dict
        ``{observable: (n_i,) values}``: other observables of the same repeats that localise the gap within
        the test (a pile's left and right flank, the lower and upper half of its band); compared with the
        simulation's, they do not enter the fit.
    """

    values: np.ndarray | None
    mean: float
    sd: float
    n: int
    source: str
    noise_sd: float = 0.0
    parts: dict = field(default_factory=dict)

    @classmethod
    def from_values(cls, values: Sequence[float], source: str, noise_sd: float = 0.0,
                    parts: Mapping | None = None) -> "Measured":
        v = np.asarray(values, dtype=np.float64)
        v = v[np.isfinite(v)]
        if v.size < 2:
            raise InputError(f"{source}: at least 2 finite measured values are needed, found {v.size}")
        kept = {k: np.asarray(x, dtype=np.float64) for k, x in (parts or {}).items()}
        kept = {k: x[np.isfinite(x)] for k, x in kept.items()}
        return cls(v, float(v.mean()), float(v.std(ddof=1)), int(v.size), source, float(noise_sd),
                   {k: x for k, x in kept.items() if x.size >= 2})


@dataclass(frozen=True)
class Observation:
    """One test the model is judged on.

    Attributes
    ----------
    name : str
    scene : str
        A scene of ``gingercal simulate`` (drop, tilt, roll, repose, ...).
    observable : str
        The scene observable compared with the measurement (SI unit of the scene, degrees for ``_deg``).
    role : {"calibration", "holdout"}
    options : dict
        Scene options.
    measured : Measured
    spread : bool
        Also compare the spread (SD over the repeats), not only the mean.
    statistic : {"mean", "median", "fraction"}
        The location statistic compared (and re-fitted, and tested for a gap).  The median, for a
        quantity whose repeats are mostly small with a few large ones (a roll where most pieces stop
        and one in ten rolls away), follows the typical repeat instead of the rare one.  The fraction
        of repeats beyond ``threshold``, for an outcome of two kinds (a piece stops or rolls away):
        near an even split the median jumps from one kind to the other, the fraction moves smoothly.
        Both need the repeats, not a published summary.
    threshold : float or None
        The fraction's threshold, in the observable's SI unit (only with ``statistic = "fraction"``).
    repeats : int or None
        Simulation repeats of this observation per model point (None: the study's).  A cheap test whose
        repeats scatter widely (a lying drop, a roll) buys a tighter simulated mean with more repeats than a
        slow test whose repeats agree to a percent (a tilt).
    """

    name: str
    scene: str
    observable: str
    role: str
    options: dict
    measured: Measured
    spread: bool = True
    note: str = ""
    statistic: str = "mean"
    repeats: int | None = None
    threshold: float | None = None

    @property
    def compares_spread(self) -> bool:
        return self.spread and self.measured.n >= 3 and math.isfinite(self.measured.sd)


@dataclass(frozen=True)
class Study:
    """A whole study (paths absolute).

    Attributes
    ----------
    materials : Path
    clump, population : Path or None
        Exactly one.
    mesh : Path or None
        The scan of the template piece (the resolution effect re-fills it).
    observations : tuple of Observation
    repeats : int
        Simulation repeats per observation and model point, where the observation sets none of its own.
    seed : int
    refit : tuple of str
        Calibrated parameters the diagnosis may re-fit (``pair.property``).
    refit_prior : float
        Prior SD of a re-fitted parameter as a fraction of its calibrated value, for a parameter whose
        calibration CI is recorded neither here (``refit_ci95``) nor in the materials file (its ``ci95``); the
        prior is part of every chi-square reported.
    refit_ci95 : dict
        ``{"pair.property": (low, high)}``: the 95 % CI of a re-fitted parameter's calibration, overriding the
        materials file's ``ci95``; the prior SD is its half-width / 1.96.
    reference_speed : float, m/s
        Impact speed at which the speed-dependent restitution equals the calibrated one (the lab's drop).
    engine : dict
        Baseline engine settings.
    """

    path: Path | None
    title: str
    materials: Path
    clump: Path | None
    population: Path | None
    mesh: Path | None
    mesh_units: str
    wall: str
    observations: tuple
    repeats: int = 16
    seed: int = 1
    refit: tuple = DEFAULT_REFIT
    refit_prior: float = 0.25
    refit_ci95: dict = field(default_factory=dict)
    reference_speed: float = math.sqrt(2 * 9.81 * 0.2)
    engine: dict = field(default_factory=dict)

    @property
    def shape_path(self) -> Path:
        return self.clump if self.clump is not None else self.population  # type: ignore[return-value]

    @property
    def observation_repeats(self) -> tuple:
        """Simulation repeats per model point of each observation (its own, or the study's)."""
        return tuple(self.repeats if o.repeats is None else o.repeats for o in self.observations)

    def by_role(self, role: str) -> list[Observation]:
        return [o for o in self.observations if o.role == role]

    def to_doc(self, relative_to: Path | None = None) -> dict[str, Any]:
        """The TOML document of this study (paths relative to ``relative_to`` where possible)."""
        def rel(p: Path | None) -> str | None:
            if p is None:
                return None
            if relative_to is not None:
                try:
                    return os.path.relpath(p, relative_to)
                except ValueError:
                    pass
            return str(p)

        doc: dict[str, Any] = {"format": FORMAT, "format_version": FORMAT_VERSION, "title": self.title,
                               "materials": rel(self.materials), "wall": self.wall, "mesh_units": self.mesh_units}
        for k in ("clump", "population", "mesh"):
            v = rel(getattr(self, k))
            if v is not None:
                doc[k] = v
        if self.engine:
            doc["engine"] = dict(self.engine)
        doc["simulation"] = {"repeats": self.repeats, "seed": self.seed, "refit": list(self.refit),
                             "refit_prior": self.refit_prior, "reference_speed": self.reference_speed}
        if self.refit_ci95:
            doc["simulation"]["refit_ci95"] = {k: [float(a), float(b)] for k, (a, b) in self.refit_ci95.items()}
        obs = []
        for o in self.observations:
            d: dict[str, Any] = {"name": o.name, "scene": o.scene, "observable": o.observable, "role": o.role,
                                 "spread": o.spread}
            if o.statistic != "mean":
                d["statistic"] = o.statistic
            if o.threshold is not None:
                d["threshold"] = o.threshold
            if o.repeats is not None:
                d["repeats"] = o.repeats
            if o.note:
                d["note"] = o.note
            if o.options:
                d["options"] = dict(o.options)
            if o.measured.values is not None:
                d["data"] = {"values": [float(x) for x in o.measured.values]}
                if o.measured.parts:
                    d["data"]["parts"] = {k: [float(x) for x in v] for k, v in o.measured.parts.items()}
            else:
                d["data"] = {"mean": o.measured.mean, "sd": o.measured.sd, "n": o.measured.n}
            if o.measured.noise_sd > 0:
                d["data"]["measurement_sd"] = o.measured.noise_sd
            obs.append(d)
        doc["observation"] = obs
        return doc


def _integer(path: Path, where: str, value, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise _fail(path, f"{where} must be an integer >= {least}, found {value!r}")
    return value


def _fail(path: Path, msg: str) -> FileFormatError:
    return FileFormatError(f"{path}: {msg}")


def _check_keys(path: Path, where: str, d: Mapping, allowed: set) -> None:
    bad = sorted(set(d) - allowed)
    if bad:
        raise _fail(path, f"{where}: unknown key(s) {', '.join(bad)}; allowed: {', '.join(sorted(allowed))}")


def _path(path: Path, doc: Mapping, key: str, required: bool = False) -> Path | None:
    v = doc.get(key)
    if v is None:
        if required:
            raise _fail(path, f"field '{key}' is missing")
        return None
    if not isinstance(v, str):
        raise _fail(path, f"field '{key}' must be a path string, found {v!r}")
    p = (path.parent / v).resolve()
    if not p.exists():
        raise _fail(path, f"field '{key}': {p} does not exist")
    return p


def _number(path: Path, where: str, v: Any, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise _fail(path, f"{where} must be a finite number{' > 0' if positive else ''}, found {v!r}")
    return float(v)


def _unit_scale(path: Path, where: str, column: str, data: Mapping) -> float:
    if "scale" in data:
        return _number(path, f"{where}.scale", data["scale"], positive=True)
    for suffix, f in UNIT_SUFFIXES.items():
        if column.endswith(suffix):
            return f
    raise _fail(path, f"{where}: cannot tell the unit of column {column!r} (no _mm/_m/_deg/_s suffix); give scale = "
                      "the factor to the observable's SI unit")


def _measured(path: Path, where: str, data: Any, scene: str = "", observable: str = "",
              options: Mapping | None = None) -> Measured:
    if not isinstance(data, dict):
        raise _fail(path, f"{where} must be a table (values, csv + column, repose_image, or mean + sd + n)")
    _check_keys(path, where, data, _DATA)
    noise = data.get("measurement_sd", 0.0)
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not math.isfinite(noise) or noise < 0:
        raise _fail(path, f"{where}.measurement_sd must be a finite number >= 0 (the observable's unit), found {noise!r}")
    noise = float(noise)
    if "values" in data:
        v = data["values"]
        if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise _fail(path, f"{where}.values must be a list of numbers")
        scale = _number(path, f"{where}.scale", data.get("scale", 1.0), positive=True)
        parts = data.get("parts", {})
        if not isinstance(parts, dict) or not all(
                isinstance(x, list) and all(isinstance(y, (int, float)) and not isinstance(y, bool) for y in x)
                for x in parts.values()):
            raise _fail(path, f"{where}.parts must be a table of observable = [numbers]")
        try:
            return Measured.from_values(np.asarray(v, dtype=np.float64) * scale, f"{path.name} {where}.values",
                                        noise * scale, {k: np.asarray(x, dtype=np.float64) * scale
                                                        for k, x in parts.items()})
        except InputError as exc:
            raise _fail(path, str(exc)) from None
    if "parts" in data and "csv" not in data:
        raise _fail(path, f"{where}.parts is read only with values = [...] or csv (the repeats the parts belong to)")
    if "repose_image" in data:
        return _repose_image(path, where, _path(path, data, "repose_image", required=True), scene, observable,
                             options or {}, noise)
    if "csv" in data:
        csv = _path(path, data, "csv", required=True)
        col = data.get("column")
        if not isinstance(col, str):
            raise _fail(path, f"{where}: give column = the CSV column of the measured repeats")
        from gingercal.io.atomic import read_text

        lines = [ln for ln in read_text(csv, "bench CSV").splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        header = [h.strip() for h in lines[0].split(",")] if lines else []
        if col not in header:
            raise FileFormatError(f"{csv}: no column {col!r}; columns are {', '.join(header) or 'none'}")
        vals = _csv_column(csv, lines, header, col)
        scale = _unit_scale(path, where, col, data)
        parts = {}
        for k, pcol in _csv_parts(path, where, data.get("parts", {}), scene, observable).items():
            if pcol not in header:
                raise FileFormatError(f"{csv}: no column {pcol!r} (part {k}); columns are {', '.join(header)}")
            parts[k] = _csv_column(csv, lines, header, pcol, empty_ok=True) * _unit_scale(path, f"{where}.parts.{k}", pcol, {})
        try:
            return Measured.from_values(vals * scale, f"{csv.name} column {col}", noise * scale, parts)
        except InputError as exc:
            raise FileFormatError(f"{csv}: {exc}") from None
    if {"mean", "sd", "n"} <= set(data):
        n = _integer(path, f"{where}.n", data["n"], 2)
        scale = _number(path, f"{where}.scale", data.get("scale", 1.0), positive=True)
        mean = _number(path, f"{where}.mean", data["mean"]) * scale
        sd = _number(path, f"{where}.sd", data["sd"], positive=True) * scale
        return Measured(None, mean, sd, int(n), "published summary (mean, SD, n)", noise * scale)
    raise _fail(path, f"{where}: give values = [...], csv + column, repose_image = \"photos.json\", or mean + sd + n")


def _csv_column(csv: Path, lines: list, header: list, col: str, empty_ok: bool = False) -> np.ndarray:
    """Column ``col`` of a bench CSV's data rows (``empty_ok``: an empty cell is NaN, a repeat where a part
    was not measured)."""
    k = header.index(col)
    vals = []
    for i, ln in enumerate(lines[1:], start=2):
        cells = ln.split(",")
        try:
            cell = cells[k].strip() if k < len(cells) else ""
            vals.append(math.nan if cell == "" and empty_ok else float(cell))
        except (IndexError, ValueError):
            raise FileFormatError(f"{csv}: data row {i - 1}, column {col!r}: not a number ({ln.strip()!r})") from None
    return np.asarray(vals, dtype=np.float64)


def _csv_parts(path: Path, where: str, parts: Any, scene: str, observable: str) -> dict:
    """``parts = { observable = "column" }`` of a CSV observation, checked against the scene's parts."""
    from gingercal.scenes.runner import get_scene

    if not isinstance(parts, dict) or not all(isinstance(c, str) for c in parts.values()):
        raise _fail(path, f"{where}.parts must be a table of scene observable = \"CSV column\"")
    known = getattr(get_scene(scene)[0], "PARTS", {}) if scene else {}
    for k in parts:
        if k not in known or k == observable:
            raise _fail(path, f"{where}.parts: {k!r} is not a part of scene {scene} that localises {observable}; "
                              f"it has {', '.join(x for x in known if x != observable) or 'none'}")
    return dict(parts)


def _repose_image(path: Path, where: str, src: Path, scene: str, observable: str, options: Mapping,
                  noise: float) -> Measured:
    """The photos' angles from a ``gingercal repose-image`` JSON: one repeat per measured photo, the observable's
    flank or half of the band, and the other flanks and halves as the parts that localise the gap."""
    from gingercal.imaging.report import FORMAT as REPOSE_IMAGE_FORMAT
    from gingercal.io.atomic import read_json

    if observable not in REPOSE_IMAGE_FIELDS:
        raise _fail(path, f"{where}: a repose-image JSON gives {', '.join(REPOSE_IMAGE_FIELDS)}, not {observable!r} "
                          "(set the observation's observable)")
    doc = read_json(src)
    if doc.get("format") != REPOSE_IMAGE_FORMAT or not isinstance(doc.get("images"), list):
        raise FileFormatError(f"{src}: not a {REPOSE_IMAGE_FORMAT} JSON (format {doc.get('format')!r}); give the file "
                              "`gingercal repose-image --json` wrote")
    ok = [r for r in doc["images"] if isinstance(r, dict) and r.get("status") == "ok"]
    bands = {tuple(float(b) for b in r["band"]) for r in ok if isinstance(r.get("band"), list) and len(r["band"]) == 2
             and all(isinstance(b, (int, float)) for b in r["band"])}
    if len(bands) > 1:
        raise FileFormatError(f"{src}: the photos were measured over different bands {sorted(bands)}; measure them "
                              "in one run of gingercal repose-image")
    if bands and scene == "repose":
        from gingercal.scenes.repose import ReposeOptions

        band = next(iter(bands))
        want = (float(options.get("band_low", ReposeOptions.band_low)),
                float(options.get("band_high", ReposeOptions.band_high)))
        if not np.allclose(band, want, atol=1e-9):
            raise _fail(path, f"{where}: the photos were measured over the band {band[0]:g}-{band[1]:g}, the simulated "
                              f"pile over {want[0]:g}-{want[1]:g}; set options band_low, band_high to match")

    def value(rec: dict, key: tuple) -> float:
        for k in key:
            rec = rec.get(k) if isinstance(rec, dict) else None
        return float(rec) if isinstance(rec, (int, float)) and not isinstance(rec, bool) else math.nan

    columns = {obs: np.array([value(r, key) for r in ok]) for obs, key in REPOSE_IMAGE_FIELDS.items()}
    if ok and REPOSE_IMAGE_FIELDS[observable][0] == "halves" and not any(isinstance(r.get("halves"), dict) for r in ok):
        raise FileFormatError(f"{src}: its photos have no halves of the band (written before they were measured); "
                              "measure them again with gingercal repose-image")
    parts = {k: v for k, v in columns.items() if k != observable and k != "angle_image_deg" and np.isfinite(v).any()}
    failed = len(doc["images"]) - len(ok)
    source = f"{src.name}: {len(ok)} photo(s) measured" + (f", {failed} failed and left out" if failed else "")
    try:
        return Measured.from_values(columns[observable], source, noise, parts)
    except InputError as exc:
        raise FileFormatError(f"{src}: {exc}") from None


def read_study(path: str | os.PathLike) -> Study:
    """Read and check a study file; every path relative to the file; every key known.

    Raises
    ------
    FileFormatError
        Missing or unknown keys, bad values, missing input files; the message names the file and the key.
    """
    path = Path(path).resolve()
    doc = read_toml(path)
    if doc.get("format") != FORMAT:
        raise _fail(path, f"field 'format' is {doc.get('format')!r}, expected {FORMAT!r}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise _fail(path, f"field 'format_version' is {doc.get('format_version')!r}, expected {FORMAT_VERSION}")
    _check_keys(path, "top level", doc, _TOP)
    materials = _path(path, doc, "materials", required=True)
    clump = _path(path, doc, "clump")
    population = _path(path, doc, "population")
    if (clump is None) == (population is None):
        raise _fail(path, "give exactly one of 'clump' and 'population'")
    mesh = _path(path, doc, "mesh")
    mesh_units = doc.get("mesh_units", "mm")
    if mesh_units not in ("mm", "m"):
        raise _fail(path, f"field 'mesh_units' is {mesh_units!r}, expected mm or m")
    wall = doc.get("wall", "steel")
    if not isinstance(wall, str):
        raise _fail(path, "field 'wall' must be a wall material key of the materials file")
    sim = doc.get("simulation", {})
    if not isinstance(sim, dict):
        raise _fail(path, "[simulation] must be a table")
    _check_keys(path, "[simulation]", sim, _SIM)
    repeats = _integer(path, "simulation.repeats", sim.get("repeats", 16), 3)
    seed = _integer(path, "simulation.seed", sim.get("seed", 1), 0)
    refit = sim.get("refit", list(DEFAULT_REFIT))
    if not isinstance(refit, list) or not all(isinstance(x, str) and x.count(".") == 1 for x in refit):
        raise _fail(path, "simulation.refit must be a list of 'pair.property' names, e.g. "
                          "\"particle-steel.restitution\"")
    prior = _number(path, "simulation.refit_prior", sim.get("refit_prior", 0.25), positive=True)
    ci_raw = sim.get("refit_ci95", {})
    if not isinstance(ci_raw, dict):
        raise _fail(path, "simulation.refit_ci95 must be a table {\"pair.property\" = [low, high]}")
    refit_ci95 = {}
    for k, v in ci_raw.items():
        if k not in refit:
            raise _fail(path, f"simulation.refit_ci95 names {k!r}, which is not in simulation.refit")
        if (not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                              and math.isfinite(x) for x in v) or not v[0] < v[1]):
            raise _fail(path, f"simulation.refit_ci95.{k} must be [low, high] with low < high, found {v!r}")
        refit_ci95[k] = (float(v[0]), float(v[1]))
    vref = _number(path, "simulation.reference_speed", sim.get("reference_speed", math.sqrt(2 * 9.81 * 0.2)),
                   positive=True)
    engine = doc.get("engine", {})
    if not isinstance(engine, dict):
        raise _fail(path, "[engine] must be a table of engine settings")
    from gingercal.dem.settings import settings_from_mapping

    settings_from_mapping(engine, path)  # checked now, used by every run
    raw = doc.get("observation")
    if not isinstance(raw, list) or not raw:
        raise _fail(path, "no [[observation]] tables; a study needs at least one observation")
    from gingercal.scenes.runner import get_scene

    obs = []
    names = set()
    for i, o in enumerate(raw):
        where = f"observation {i + 1}"
        if not isinstance(o, dict):
            raise _fail(path, f"{where} must be a table")
        _check_keys(path, where, o, _OBS)
        name = o.get("name")
        if not isinstance(name, str) or not name:
            raise _fail(path, f"{where}: field 'name' is missing")
        if name in names:
            raise _fail(path, f"{where}: name {name!r} is used twice")
        names.add(name)
        where = f"observation {name!r}"
        scene = o.get("scene")
        if not isinstance(scene, str):
            raise _fail(path, f"{where}: field 'scene' is missing")
        try:
            module, _ = get_scene(scene)
        except InputError as exc:
            raise _fail(path, f"{where}: {exc}") from None
        observable = o.get("observable", module.MEASURED)
        if observable not in module.OBSERVABLES:
            raise _fail(path, f"{where}: scene {scene} has no observable {observable!r}; it has "
                              f"{', '.join(module.OBSERVABLES)}")
        role = o.get("role")
        if role not in ROLES:
            raise _fail(path, f"{where}: field 'role' is {role!r}, expected calibration or holdout")
        options = o.get("options", {})
        if not isinstance(options, dict):
            raise _fail(path, f"{where}.options must be a table of scene options")
        spread = o.get("spread", True)
        if not isinstance(spread, bool):
            raise _fail(path, f"{where}.spread must be true or false")
        statistic = o.get("statistic", "mean")
        if statistic not in STATISTICS:
            raise _fail(path, f"{where}.statistic is {statistic!r}, expected mean, median or fraction")
        threshold = o.get("threshold")
        if statistic == "fraction":
            if threshold is None:
                raise _fail(path, f"{where}: statistic = \"fraction\" needs threshold = X (the observable's SI unit): "
                                  "the fraction of repeats beyond X is compared")
            threshold = _number(path, f"{where}.threshold", threshold)
        elif threshold is not None:
            raise _fail(path, f"{where}.threshold is only read with statistic = \"fraction\"; remove it or set the "
                              "statistic")
        obs_repeats = o.get("repeats")
        if obs_repeats is not None:
            obs_repeats = _integer(path, f"{where}.repeats (simulation repeats)", obs_repeats, 3)
        measured = _measured(path, f"{where}.data", o.get("data"), scene, observable, options)
        if statistic != "mean" and measured.values is None:
            raise _fail(path, f"{where}: statistic = \"{statistic}\" needs the repeats (data.values or data.csv), not "
                              "a published mean and SD")
        obs.append(Observation(name, scene, observable, role, dict(options), measured, spread, str(o.get("note", "")),
                               statistic, obs_repeats, threshold))
    return Study(path, str(doc.get("title", path.stem)), materials, clump, population, mesh, mesh_units, wall,
                 tuple(obs), int(repeats), int(seed), tuple(refit), prior, refit_ci95=refit_ci95, reference_speed=vref,
                 engine=dict(engine))


def write_study(path: str | os.PathLike, study: Study) -> Path:
    """Write ``study`` as TOML (atomically), paths relative to the file's folder."""
    import tomli_w

    from gingercal.io.atomic import atomic_write_text

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = study.to_doc(path.parent.resolve())
    return atomic_write_text(path, "# made by gingercal diagnose; see docs/diagnose.md\n" + tomli_w.dumps(doc))


__all__ = ["DEFAULT_REFIT", "FORMAT", "Measured", "Observation", "Study", "read_study", "write_study"]
