"""The lab file of ``gingercal pipeline``: a strict ``gingercal.pipeline`` TOML manifest.

Format ``gingercal.pipeline``, version 1 (paths relative to the manifest).  Every
section but ``[materials]`` and ``[bench.*]`` is optional; a step whose section is
absent is not run (and the steps that need it say so).  docs/pipeline.md has the
whole schema; in short::

    format = "gingercal.pipeline"
    format_version = 1
    title = "seed ginger, lab X"      # optional, printed in the report
    seed = 1                          # base seed of every random step

    [materials]
    base = "defaults"                 # or a materials.toml to start from
    [fill]                            # scan -> clump
    mesh = "meshes/ginger_01.stl"
    max_spheres = 20
    [bench.restitution]               # one table per bench test (any subset of the seven)
    csv = "bench/restitution.csv"
    [check]                           # simulate the particle-steel tests; invert some
    tests = ["restitution", "sliding", "rolling"]
    inverse = ["restitution", "rolling"]
    [repose_image]                    # pile photos -> the target angle
    photos = ["photos/pile_01.jpg"]
    [scene]                           # the repose scene of every design step
    cylinder_diameter = 0.16
    [ascent]                          # steepest-ascent path
    factors = { e1 = "pp-restitution", f3 = "pp-sliding", f4 = "pp-rolling" }
    steps = 6
    [bbd]                             # Box-Behnken around the path's best step
    centre_points = 5
    [search]                          # or beside them: the GP sequential design
    factors = { e1 = "pp-restitution", f3 = "pp-sliding", f4 = "pp-rolling" }
    [fit]                             # response surface (or GP), ANOVA, solve
    [validate]                        # simulate the solution again
    [diagnose]                        # the sim-to-real gap
    study = "diagnose/study.toml"
    [run]                             # where the batch steps run
    workers = 2

A misspelt key, an unknown section, a missing file or an option out of range is
an error naming the file and the key, before anything runs.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from gingercal.bench.registry import BENCH_TESTS
from gingercal.errors import FileFormatError, InputError
from gingercal.io.toml_file import read_toml

FORMAT = "gingercal.pipeline"
FORMAT_VERSION = 1

#: The particle-steel bench tests that have a simulated counterpart (``[check]``).
CHECK_TESTS = ("restitution", "sliding", "rolling")
#: The particle-particle bench tests whose per-repeat range can bound a design factor.
RANGE_TESTS = {"pp-restitution": "restitution", "pp-sliding": "sliding_friction", "pp-rolling": "rolling_friction"}


@dataclass(frozen=True)
class BenchStep:
    """One ``[bench.TEST]`` table: the CSV (resolved against the manifest) and the test's options."""

    test: str
    csv: Path
    options: dict[str, Any]
    drop_bad_rows: bool = False


@dataclass(frozen=True)
class FillSection:
    """``[fill]``: the scan mesh and the fill options (lengths in mm, as ``gingercal fill``)."""

    mesh: Path
    units: str = "mm"
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CheckSection:
    """``[check]``: simulated bench tests (``tests``), those also inverted (``inverse``), repeats and options."""

    tests: tuple[str, ...]
    inverse: tuple[str, ...] = ()
    repeats: int = 4
    tolerance: float = 0.25
    max_trials: int = 8
    options: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class ReposeImageSection:
    """``[repose_image]``: the pile photos and the measurement options of ``gingercal repose-image``."""

    photos: tuple[Path, ...]
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SceneSection:
    """``[scene]``: the repose scene's options (or a scene file) for every design run."""

    options: dict[str, Any] = field(default_factory=dict)
    scene_file: Path | None = None
    flank: str = "pooled"
    measure: str = "image"


@dataclass(frozen=True)
class AscentSection:
    """``[ascent]``: factor -> (low, high) or the pp bench test whose repeats' range bounds it."""

    factors: dict[str, Any]
    steps: int = 6
    replicates: int = 1


@dataclass(frozen=True)
class SearchSection:
    """``[search]``: the GP sequential design (``gingercal optimise search --method gp``) over the same factors."""

    factors: dict[str, Any]
    budget: int = 30
    tol: float | None = None
    replicates: int = 3
    initial: int | None = None


@dataclass(frozen=True)
class BbdSection:
    centre_points: int = 5
    replicates: int = 1


@dataclass(frozen=True)
class FitSection:
    """``[fit]``: model order, method, elimination alpha and the target (``"photos"`` or a number, deg)."""

    model: str = "auto"
    method: str = "rsm"
    alpha: float = 0.1
    target: Any = "photos"
    solve_model: str = "full"


@dataclass(frozen=True)
class ValidateSection:
    points: int = 1
    replicates: int = 2


@dataclass(frozen=True)
class DiagnoseSection:
    """``[diagnose]``: a study file whose materials and shape the pipeline replaces with its own products."""

    study: Path
    repeats: int | None = None
    budget: int | None = None
    levels: int = 4
    verify: int = 2
    effects: tuple[str, ...] | None = None
    bootstrap: int = 200


@dataclass(frozen=True)
class RunSection:
    workers: int = 2
    retries: int = 2


@dataclass(frozen=True)
class Manifest:
    """A parsed, checked pipeline manifest (sections absent from the file are None)."""

    path: Path
    materials_base: Path | None  # None: the default ginger/steel materials
    bench: tuple[BenchStep, ...]
    title: str = ""
    seed: int = 1
    fill: FillSection | None = None
    check: CheckSection | None = None
    repose_image: ReposeImageSection | None = None
    scene: SceneSection | None = None
    ascent: AscentSection | None = None
    search: SearchSection | None = None
    bbd: BbdSection | None = None
    fit: FitSection | None = None
    validate: ValidateSection | None = None
    diagnose: DiagnoseSection | None = None
    run: RunSection = RunSection()

    def bench_step(self, test: str) -> BenchStep | None:
        return next((b for b in self.bench if b.test == test), None)


def _fail(path: Path, msg: str) -> FileFormatError:
    return FileFormatError(f"{path}: {msg}")


def _check_keys(path: Path, where: str, raw: dict, allowed: list[str]) -> None:
    unknown = sorted(set(raw) - set(allowed))
    if unknown:
        raise _fail(path, f"{where} has unknown key(s) {', '.join(unknown)}; allowed: {', '.join(allowed)}")


def _table(path: Path, name: str, raw: Any, allowed: list[str]) -> dict:
    if not isinstance(raw, dict):
        raise _fail(path, f"[{name}] must be a table")
    _check_keys(path, f"table {name}", raw, allowed)
    return raw


def _resolve_file(path: Path, where: str, value: Any, what: str) -> Path:
    if not isinstance(value, str) or not value:
        raise _fail(path, f"{where} must be a path (string) to {what}, found {value!r}")
    p = Path(value)
    p = p if p.is_absolute() else path.parent / p
    if not p.exists():
        raise _fail(path, f"{where} = {value!r}: file not found (resolved to {p})")
    if p.is_dir():
        raise _fail(path, f"{where} = {value!r}: is a folder, expected {what}")
    return p


def _int(path: Path, where: str, v: Any, lo: int, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise _fail(path, f"{where} must be an integer {rng}, found {v!r}")
    return v


def _num(path: Path, where: str, v: Any, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo < v < hi:
        raise _fail(path, f"{where} must be a number in ({lo:g}, {hi:g}), found {v!r}")
    return float(v)


def _choice(path: Path, where: str, v: Any, options: tuple[str, ...]) -> str:
    if v not in options:
        raise _fail(path, f"{where} is {v!r}; expected one of {', '.join(options)}")
    return v


def _names(path: Path, where: str, v: Any, options: tuple[str, ...]) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise _fail(path, f"{where} must be a list of names ({', '.join(options)})")
    for x in v:
        _choice(path, f"{where} entry", x, options)
    if len(set(v)) != len(v):
        raise _fail(path, f"{where} names a test twice: {v}")
    return tuple(v)


def _parse_materials(path: Path, raw: Any) -> dict[str, Any]:
    raw = _table(path, "materials", raw, ["base"])
    base = raw.get("base", "defaults")
    if base == "defaults":
        return {"materials_base": None}
    return {"materials_base": _resolve_file(path, "materials.base", base, "a materials .toml file")}


def _parse_bench(path: Path, raw: Any) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise _fail(path, "bench must be a table of bench tests")
    unknown = sorted(set(raw) - set(BENCH_TESTS))
    if unknown:
        raise _fail(path, f"table bench has unknown test(s) {', '.join(unknown)}; tests are: {', '.join(BENCH_TESTS)}")
    steps = []
    for name in BENCH_TESTS:  # registry order, whatever the manifest's order
        if name not in raw:
            continue
        where = f"table bench.{name}"
        t = raw[name]
        if not isinstance(t, dict):
            raise _fail(path, f"{where} must be a table with csv = PATH")
        opt_names = [o.name for o in BENCH_TESTS[name].options]
        _check_keys(path, where, t, ["csv", "drop_bad_rows"] + opt_names)
        if "csv" not in t:
            raise _fail(path, f"{where} is missing 'csv' (the bench CSV, relative to the manifest)")
        drop = t.get("drop_bad_rows", False)
        if not isinstance(drop, bool):
            raise _fail(path, f"{where} drop_bad_rows must be true or false, found {drop!r}")
        options = {k: v for k, v in t.items() if k in opt_names}
        try:
            BENCH_TESTS[name].resolve_options(options)
        except InputError as exc:
            raise _fail(path, f"{where} {exc}") from None
        steps.append(BenchStep(name, _resolve_file(path, f"{where} csv", t["csv"], "a bench CSV"), options, drop))
    return {"bench": tuple(steps)}


#: ``[fill]`` keys -> FillOptions field (lengths given in mm are converted to m).
_FILL_KEYS = {"method": "method", "max_spheres": "max_spheres", "tolerance_volume_pct": "tolerance_volume_pct",
              "tolerance_surface_mm": "tolerance_surface", "min_radius_mm": "min_radius",
              "max_protrusion_mm": "max_protrusion", "radius_mm": "radius", "smoothing": "smoothing",
              "seed": "seed", "grid_nodes": "grid_nodes"}


def _parse_fill(path: Path, raw: Any) -> dict[str, Any]:
    from gingercal.shape.fill import FillOptions

    raw = _table(path, "fill", raw, ["mesh", "units", *_FILL_KEYS])
    if "mesh" not in raw:
        raise _fail(path, "table fill is missing 'mesh' (the scan, STL/PLY/OBJ/OFF, relative to the manifest)")
    mesh = _resolve_file(path, "fill.mesh", raw["mesh"], "a mesh file")
    units = _choice(path, "fill.units", raw.get("units", "mm"), ("mm", "m"))
    opts = {}
    for k, f in _FILL_KEYS.items():
        if k in raw:
            v = raw[k]
            opts[f] = v / 1000.0 if k.endswith("_mm") and isinstance(v, (int, float)) else v
    try:
        FillOptions(**opts)
    except (InputError, TypeError) as exc:
        raise _fail(path, f"table fill: {exc}") from None
    return {"fill": FillSection(mesh, units, opts)}


def _parse_check(path: Path, raw: Any) -> dict[str, Any]:
    raw = _table(path, "check", raw, ["tests", "inverse", "repeats", "tolerance", "max_trials", *CHECK_TESTS])
    tests = _names(path, "check.tests", raw.get("tests", list(CHECK_TESTS)), CHECK_TESTS)
    inverse = _names(path, "check.inverse", raw.get("inverse", []), tests)
    options: dict[str, dict] = {}
    for t in CHECK_TESTS:
        if t in raw:
            if not isinstance(raw[t], dict):
                raise _fail(path, f"check.{t} must be a table of scene options")
            options[t] = dict(raw[t])
    return {"check": CheckSection(tests, inverse, _int(path, "check.repeats", raw.get("repeats", 4), 2),
                                  _num(path, "check.tolerance", raw.get("tolerance", 0.25), 0.0, 10.0),
                                  _int(path, "check.max_trials", raw.get("max_trials", 8), 2), options)}


def _parse_repose_image(path: Path, raw: Any) -> dict[str, Any]:
    from gingercal.imaging.options import MeasureOptions

    allowed = ["photos", "band", "threshold", "polarity", "floor_roll", "robust", "px_per_mm", "smoothing_px"]
    raw = _table(path, "repose_image", raw, allowed)
    photos = raw.get("photos")
    if not isinstance(photos, list) or not photos:
        raise _fail(path, "repose_image.photos must be a non-empty list of image paths")
    files = tuple(_resolve_file(path, f"repose_image.photos[{i}]", p, "an image") for i, p in enumerate(photos))
    opts = {k: (tuple(v) if k == "band" and isinstance(v, list) else v) for k, v in raw.items() if k != "photos"}
    try:
        MeasureOptions(**opts)
    except (InputError, TypeError) as exc:
        raise _fail(path, f"table repose_image: {exc}") from None
    return {"repose_image": ReposeImageSection(files, opts)}


def _parse_scene(path: Path, raw: Any) -> dict[str, Any]:
    from gingercal.scenes.base import options_from_mapping
    from gingercal.scenes.runner import get_scene

    if not isinstance(raw, dict):
        raise _fail(path, "[scene] must be a table of repose scene options")
    raw = dict(raw)
    scene_file = raw.pop("scene_file", None)
    flank = _choice(path, "scene.flank", raw.pop("flank", "pooled"), ("pooled", "left", "right"))
    measure = _choice(path, "scene.measure", raw.pop("measure", "image"), ("image", "positions"))
    _, cls = get_scene("repose")
    try:
        options_from_mapping(cls, raw, f"{path}: table scene (repose scene options)")
    except FileFormatError as exc:
        raise FileFormatError(str(exc)) from None
    sf = _resolve_file(path, "scene.scene_file", scene_file, "a scene file") if scene_file is not None else None
    return {"scene": SceneSection(raw, sf, flank, measure)}


def _factors(path: Path, where: str, factors: Any) -> dict[str, Any]:
    """``factor = [low, high]`` or ``factor = "pp-TEST"`` (that bench test's per-repeat range)."""
    if not isinstance(factors, dict) or not factors:
        raise _fail(path, f"{where} must be a table: factor = [low, high] or the pp bench test "
                          f"({', '.join(RANGE_TESTS)}) whose repeats' range bounds it")
    out: dict[str, Any] = {}
    for name, v in factors.items():
        w = f"{where}.{name}"
        if isinstance(v, str):
            out[name] = _choice(path, w, v, tuple(RANGE_TESTS))
        elif (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                          for x in v) and v[0] < v[1]):
            out[name] = (float(v[0]), float(v[1]))
        else:
            raise _fail(path, f"{w} must be [low, high] with low < high, or a pp bench test name; found {v!r}")
    return out


def _parse_ascent(path: Path, raw: Any) -> dict[str, Any]:
    raw = _table(path, "ascent", raw, ["factors", "steps", "replicates"])
    out = _factors(path, "ascent.factors", raw.get("factors"))
    if not 3 <= len(out) <= 7:
        raise _fail(path, f"ascent.factors has {len(out)} factor(s); a Box-Behnken design needs 3 to 7")
    return {"ascent": AscentSection(out, _int(path, "ascent.steps", raw.get("steps", 6), 3, 20),
                                    _int(path, "ascent.replicates", raw.get("replicates", 1), 1, 10))}


def _parse_search(path: Path, raw: Any) -> dict[str, Any]:
    raw = _table(path, "search", raw, ["method", "factors", "budget", "tol", "replicates", "initial"])
    _choice(path, "search.method", raw.get("method", "gp"), ("gp",))
    return {"search": SearchSection(
        _factors(path, "search.factors", raw.get("factors")), _int(path, "search.budget", raw.get("budget", 30), 4),
        _num(path, "search.tol", raw["tol"], 0.0, 90.0) if "tol" in raw else None,
        _int(path, "search.replicates", raw.get("replicates", 3), 1, 30),
        _int(path, "search.initial", raw["initial"], 2) if "initial" in raw else None)}


def _parse_bbd(path: Path, raw: Any) -> dict[str, Any]:
    raw = _table(path, "bbd", raw, ["centre_points", "replicates"])
    return {"bbd": BbdSection(_int(path, "bbd.centre_points", raw.get("centre_points", 5), 1, 20),
                              _int(path, "bbd.replicates", raw.get("replicates", 1), 1, 10))}


def _parse_fit(path: Path, raw: Any) -> dict[str, Any]:
    raw = _table(path, "fit", raw, ["model", "method", "alpha", "target", "solve_model"])
    target = raw.get("target", "photos")
    if target != "photos":
        target = _num(path, "fit.target", target, 0.0, 90.0)
    return {"fit": FitSection(_choice(path, "fit.model", raw.get("model", "auto"),
                                      ("auto", "linear", "2fi", "quadratic", "cubic")),
                              _choice(path, "fit.method", raw.get("method", "rsm"), ("rsm", "gp")),
                              _num(path, "fit.alpha", raw.get("alpha", 0.1), 0.0, 1.0), target,
                              _choice(path, "fit.solve_model", raw.get("solve_model", "full"), ("full", "reduced")))}


def _parse_validate(path: Path, raw: Any) -> dict[str, Any]:
    raw = _table(path, "validate", raw, ["points", "replicates"])
    return {"validate": ValidateSection(_int(path, "validate.points", raw.get("points", 1), 1, 10),
                                        _int(path, "validate.replicates", raw.get("replicates", 2), 1, 30))}


def _parse_diagnose(path: Path, raw: Any) -> dict[str, Any]:
    from gingercal.diagnose.effects import LIBRARY

    raw = _table(path, "diagnose", raw, ["study", "repeats", "budget", "levels", "verify", "effects", "bootstrap"])
    if "study" not in raw:
        raise _fail(path, "table diagnose is missing 'study' (a gingercal.study file; its materials and shape are "
                          "replaced by the pipeline's)")
    effects = raw.get("effects")
    if effects is not None:
        effects = _names(path, "diagnose.effects", effects, tuple(LIBRARY))
    return {"diagnose": DiagnoseSection(
        _resolve_file(path, "diagnose.study", raw["study"], "a study .toml file"),
        _int(path, "diagnose.repeats", raw["repeats"], 2) if "repeats" in raw else None,
        _int(path, "diagnose.budget", raw["budget"], 1) if "budget" in raw else None,
        _int(path, "diagnose.levels", raw.get("levels", 4), 3, 12),
        _int(path, "diagnose.verify", raw.get("verify", 2), 0, 10), effects,
        _int(path, "diagnose.bootstrap", raw.get("bootstrap", 200), 20))}


def _parse_run(path: Path, raw: Any) -> dict[str, Any]:
    raw = _table(path, "run", raw, ["workers", "retries"])
    return {"run": RunSection(_int(path, "run.workers", raw.get("workers", 2), 0, 512),
                              _int(path, "run.retries", raw.get("retries", 2), 0, 10))}


#: Top-level manifest sections and their parsers; each returns fields of :class:`Manifest`.
SECTIONS: dict[str, Callable[[Path, Any], dict[str, Any]]] = {
    "materials": _parse_materials,
    "fill": _parse_fill,
    "bench": _parse_bench,
    "check": _parse_check,
    "repose_image": _parse_repose_image,
    "scene": _parse_scene,
    "ascent": _parse_ascent,
    "search": _parse_search,
    "bbd": _parse_bbd,
    "fit": _parse_fit,
    "validate": _parse_validate,
    "diagnose": _parse_diagnose,
    "run": _parse_run,
}

#: A section -> the sections it cannot do without.
NEEDS = {
    "check": ("fill",),
    "ascent": ("fill", "scene"),
    "search": ("fill", "scene"),
    "bbd": ("ascent",),
    "fit": ("bbd",),
    "validate": ("fit",),
    "diagnose": ("fill",),
}


def read_manifest(path: str | os.PathLike) -> Manifest:
    """Read and check a ``gingercal.pipeline`` manifest.

    Raises
    ------
    FileFormatError
        Missing file, bad TOML, wrong format, an unknown section or key, a
        missing or unreadable input, an option out of range, a section
        without the sections it needs.
    """
    path = Path(path)
    doc = read_toml(path)
    allowed = ["format", "format_version", "title", "seed", *SECTIONS]
    _check_keys(path, "the manifest", doc, allowed)
    if doc.get("format") != FORMAT:
        raise _fail(path, f"'format' is {doc.get('format')!r}, expected {FORMAT!r}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise _fail(path, f"'format_version' is {doc.get('format_version')!r}, this gingercal reads {FORMAT_VERSION}")
    title = doc.get("title", "")
    if not isinstance(title, str):
        raise _fail(path, f"'title' must be a string, found {title!r}")
    fields: dict[str, Any] = {"materials_base": None, "bench": (), "title": title,
                              "seed": _int(path, "'seed'", doc.get("seed", 1), 0)}
    for name, parse in SECTIONS.items():
        if name in doc:
            fields.update(parse(path, doc[name]))
    for name, needs in NEEDS.items():
        if name in doc:
            missing = [n for n in needs if n not in doc]
            if missing:
                raise _fail(path, f"[{name}] needs [{'], ['.join(missing)}] too")
    m = Manifest(path=path, **fields)
    for sec, name in ((m.ascent, "ascent"), (m.search, "search")):
        for f, v in (sec.factors.items() if sec is not None else ()):
            if isinstance(v, str) and m.bench_step(v) is None:
                raise _fail(path, f"{name}.factors.{f} = {v!r} takes its range from the bench test {v}, "
                                  f"but there is no [bench.{v}]")
    if m.check is not None:
        missing = [t for t in m.check.tests if m.bench_step(t) is None]
        if missing:
            raise _fail(path, f"check.tests names {', '.join(missing)} without its [bench.{missing[0]}]")
    if m.search is not None and m.repose_image is None and (m.fit is None or m.fit.target == "photos"):
        raise _fail(path, "[search] aims at the photos' angle, but there is no [repose_image]; add the photos or "
                          "give [fit] target = ANGLE_DEG")
    if m.fit is not None and m.fit.target == "photos" and m.repose_image is None:
        raise _fail(path, "fit.target is 'photos' (the default) but there is no [repose_image]; add the photos "
                          "or give fit.target = ANGLE_DEG")
    return m
