"""The schema of a custom scene file: walls, insertion regions, motions, stop criteria and outputs, read strictly.

A scene file with ``scene = "custom"`` (format ``gingercal.scene``, docs/scene-file.md) carries the
tables ``[[walls]]``, ``[[insert]]``, ``[stop]`` and ``[output]`` besides ``[options]`` and
``[engine]``.  This module turns them into frozen specs; every key is checked (an unknown key is an
error naming the file and the key), every number with its unit.  The specs are plain data: the
walls and regions of the engine are built from them by :mod:`gingercal.scenes.custom`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gingercal.errors import FileFormatError
from gingercal.scenes.insertion import BoxRegion, CylinderRegion

#: The top-level tables a custom scene file may carry besides ``[options]`` and ``[engine]``.
TABLES = ("walls", "insert", "stop", "output")

WALL_TYPES = ("plane", "rectangle", "cylinder", "mesh")
#: Geometry keys of each wall type: (required, optional).
WALL_GEOMETRY = {
    "plane": (("point", "normal"), ()),
    "rectangle": (("centre", "normal", "axis1", "size"), ()),
    "cylinder": (("centre", "axis", "radius", "length"), ()),
    "mesh": (("path", "units"), ("translate", "sha256")),
}
WALL_COMMON = ("type", "name", "material", "velocity", "angular_velocity", "pivot", "start", "stop")
#: Length units a mesh file may be in, and their factor to metres.
MESH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}

REGION_TYPES = ("box", "cylinder")
REGION_KEYS = {"box": (("lo", "hi"), ()), "cylinder": (("radius", "z_min", "z_max"), ("centre",))}
INSERT_COMMON = ("region", "count", "fill_height", "velocity", "scale_spread", "fractions", "gap")

STOP_KEYS = ("time", "rest_energy", "rest_hold", "rest_rotation", "after_motion")
#: Default hold of the rest criterion, s.
DEFAULT_REST_HOLD = 0.1

#: Observable groups ``[output] report`` may name (docs/scene-file.md lists what each reports).
REPORT_GROUPS = ("time", "kinetic_energy", "com", "box", "pile_angle")
OUTPUT_KEYS = ("report", "box", "pile_angle")
PILE_KEYS = ("floor_z", "azimuths", "band_low", "band_high", "box")


def _fail(where: str, msg: str) -> FileFormatError:
    return FileFormatError(f"{where}: {msg}")


def _table(raw: Any, where: str, key: str) -> dict:
    if not isinstance(raw, Mapping):
        raise _fail(where, f"{key} must be a table, found {raw!r}")
    return dict(raw)


def _check_keys(d: Mapping, allowed: Sequence[str], required: Sequence[str], where: str, key: str) -> None:
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise _fail(where, f"{key} has unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    missing = [k for k in required if k not in d]
    if missing:
        raise _fail(where, f"{key} is missing {', '.join(missing)}")


def _number(v: Any, where: str, key: str, unit: str, low: float | None = None, strict: bool = True) -> float:
    """A finite number, optionally > low (strict) or >= low."""
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if ok and low is not None:
        ok = v > low if strict else v >= low
    if not ok:
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        raise _fail(where, f"{key} must be a finite number{bound} ({unit}), found {v!r}")
    return float(v)


def _integer(v: Any, where: str, key: str, low: int) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < low:
        raise _fail(where, f"{key} must be an integer >= {low}, found {v!r}")
    return int(v)


def _vector(v: Any, where: str, key: str, unit: str, n: int = 3, nonzero: bool = False) -> tuple:
    ok = isinstance(v, (list, tuple)) and len(v) == n and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    if not ok:
        raise _fail(where, f"{key} must be {n} finite numbers ({unit}), found {v!r}")
    if nonzero and not any(float(x) != 0.0 for x in v):
        raise _fail(where, f"{key} must not be the zero vector, found {v!r}")
    return tuple(float(x) for x in v)


def _string(v: Any, where: str, key: str, choices: Sequence[str] | None = None) -> str:
    if not isinstance(v, str) or (choices is not None and v not in choices):
        expected = f"one of {', '.join(choices)}" if choices is not None else "a string"
        raise _fail(where, f"{key} is {v!r}, expected {expected}")
    return v


def _bool(v: Any, where: str, key: str) -> bool:
    if not isinstance(v, bool):
        raise _fail(where, f"{key} must be true or false, found {v!r}")
    return v


def _sha256(path: Path) -> str:
    from gingercal.io.provenance import sha256_file

    return sha256_file(path)


# -- walls ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class WallSpec:
    """One wall of a custom scene and its prescribed motion.

    Attributes
    ----------
    type : {"plane", "rectangle", "cylinder", "mesh"}
    name : str
    material : str
        Name of a wall material of the materials file.
    geometry : dict
        The type's keys, m (``mesh``: ``path`` absolute, ``units``, ``scale`` m per file unit,
        ``translate`` m, ``sha256`` of the file).
    velocity : (3,) float, m/s
    angular_velocity : (3,) float, rad/s (world frame)
    pivot : (3,) float or None, m
        Point the rotation is about (it moves with the translation); None: the wall's centre.
    start : float, s
        The motion is switched on at this simulated time ...
    stop : float or None, s
        ... and off at this one (None: never).
    """

    type: str
    name: str
    material: str
    geometry: dict
    velocity: tuple = (0.0, 0.0, 0.0)
    angular_velocity: tuple = (0.0, 0.0, 0.0)
    pivot: tuple | None = None
    start: float = 0.0
    stop: float | None = None

    @property
    def moves(self) -> bool:
        return any(v != 0.0 for v in self.velocity) or any(w != 0.0 for w in self.angular_velocity)


def parse_wall(raw: Any, where: str, key: str, base_dir: Path | None) -> WallSpec:
    """A :class:`WallSpec` from one ``[[walls]]`` table; mesh paths relative to ``base_dir`` (None: as given)."""
    d = _table(raw, where, key)
    kind = _string(d.get("type"), where, f"{key}.type", WALL_TYPES)
    req, opt = WALL_GEOMETRY[kind]
    _check_keys(d, WALL_COMMON + req + opt, ("type",) + req, where, f"{key} ({kind})")
    g: dict[str, Any] = {}
    if kind == "plane":
        g["point"] = _vector(d["point"], where, f"{key}.point", "m")
        g["normal"] = _vector(d["normal"], where, f"{key}.normal", "1", nonzero=True)
    elif kind == "rectangle":
        g["centre"] = _vector(d["centre"], where, f"{key}.centre", "m")
        g["normal"] = _vector(d["normal"], where, f"{key}.normal", "1", nonzero=True)
        g["axis1"] = _vector(d["axis1"], where, f"{key}.axis1", "1", nonzero=True)
        n, a = np.array(g["normal"]), np.array(g["axis1"])
        if np.linalg.norm(np.cross(n, a)) < 1e-9 * np.linalg.norm(n) * np.linalg.norm(a):
            raise _fail(where, f"{key}.axis1 {list(g['axis1'])} is parallel to the normal, expected a direction in "
                               "the rectangle's plane")
        size = _vector(d["size"], where, f"{key}.size", "m", n=2)
        if min(size) <= 0:
            raise _fail(where, f"{key}.size must be two side lengths > 0 (m), found {list(size)}")
        g["size"] = size
    elif kind == "cylinder":
        g["centre"] = _vector(d["centre"], where, f"{key}.centre", "m")
        g["axis"] = _vector(d["axis"], where, f"{key}.axis", "1", nonzero=True)
        g["radius"] = _number(d["radius"], where, f"{key}.radius", "m", 0.0)
        g["length"] = _number(d["length"], where, f"{key}.length", "m", 0.0)
    else:
        p = Path(_string(d["path"], where, f"{key}.path"))
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        if not p.is_file():
            raise _fail(where, f"{key}.path: mesh file {p} does not exist (paths are relative to the scene file)")
        units = _string(d["units"], where, f"{key}.units", tuple(MESH_UNITS))
        sha = _sha256(p)
        if "sha256" in d and d["sha256"] != sha:
            raise _fail(where, f"{key}.sha256 is {d['sha256']!r} but {p} has {sha}: the mesh changed")
        g.update(path=str(p.resolve()), units=units, scale=MESH_UNITS[units], sha256=sha,
                 translate=_vector(d.get("translate", (0.0, 0.0, 0.0)), where, f"{key}.translate", "m"))
    name = _string(d.get("name", key), where, f"{key}.name")
    material = _string(d.get("material", "steel"), where, f"{key}.material")
    vel = _vector(d.get("velocity", (0.0, 0.0, 0.0)), where, f"{key}.velocity", "m/s")
    omega = _vector(d.get("angular_velocity", (0.0, 0.0, 0.0)), where, f"{key}.angular_velocity", "rad/s")
    pivot = _vector(d["pivot"], where, f"{key}.pivot", "m") if "pivot" in d else None
    start = _number(d.get("start", 0.0), where, f"{key}.start", "s", 0.0, strict=False)
    stop = _number(d["stop"], where, f"{key}.stop", "s", start) if "stop" in d else None
    spec = WallSpec(kind, name, material, g, vel, omega, pivot, start, stop)
    if not spec.moves and any(k in d for k in ("start", "stop", "pivot")):
        raise _fail(where, f"{key} has start, stop or pivot but no velocity or angular_velocity: a wall without a "
                           "motion cannot start or stop")
    return spec


# -- insertion -----------------------------------------------------------------------------


@dataclass(frozen=True)
class InsertSpec:
    """One ``[[insert]]`` table: a region filled with the scene's pieces at time 0.

    Attributes
    ----------
    region : dict
        ``{"type": "box", "lo": (3,), "hi": (3,)}`` or ``{"type": "cylinder", "radius", "z_min", "z_max",
        "centre": (2,)}``, m.
    count : int or None
    fill_height : float or None, m
    velocity : (3,) float, m/s
        Initial velocity of every piece inserted here.
    scale_spread : float
        Relative SD of a random size factor per piece.
    fractions : tuple or None
        Mixing fractions by number, one per clump of the population (None: equal).
    gap : float, m
        Clearance between pieces at insertion.
    """

    region: dict
    count: int | None = None
    fill_height: float | None = None
    velocity: tuple = (0.0, 0.0, 0.0)
    scale_spread: float = 0.0
    fractions: tuple | None = None
    gap: float = 0.0

    def region_object(self) -> BoxRegion | CylinderRegion:
        r = self.region
        if r["type"] == "box":
            return BoxRegion(tuple(r["lo"]), tuple(r["hi"]))
        return CylinderRegion(r["radius"], r["z_min"], r["z_max"], tuple(r["centre"]))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (lo, hi) of the region, m, capped at ``fill_height``."""
        lo, hi = self.region_object().bounds()
        hi = hi.copy()
        if self.fill_height is not None:
            hi[2] = min(hi[2], self.fill_height)
        return lo, hi


def parse_insert(raw: Any, where: str, key: str) -> InsertSpec:
    """An :class:`InsertSpec` from one ``[[insert]]`` table."""
    d = _table(raw, where, key)
    kind = _string(d.get("region"), where, f"{key}.region", REGION_TYPES)
    req, opt = REGION_KEYS[kind]
    _check_keys(d, INSERT_COMMON + req + opt, ("region",) + req, where, f"{key} ({kind})")
    if kind == "box":
        lo = _vector(d["lo"], where, f"{key}.lo", "m")
        hi = _vector(d["hi"], where, f"{key}.hi", "m")
        if any(h <= l for l, h in zip(lo, hi)):
            raise _fail(where, f"{key}: hi {list(hi)} must exceed lo {list(lo)} on every axis (m)")
        region = {"type": "box", "lo": lo, "hi": hi}
    else:
        z0 = _number(d["z_min"], where, f"{key}.z_min", "m")
        z1 = _number(d["z_max"], where, f"{key}.z_max", "m", z0)
        region = {"type": "cylinder", "radius": _number(d["radius"], where, f"{key}.radius", "m", 0.0),
                  "z_min": z0, "z_max": z1,
                  "centre": _vector(d.get("centre", (0.0, 0.0)), where, f"{key}.centre", "m", n=2)}
    if "count" not in d and "fill_height" not in d:
        raise _fail(where, f"{key} needs count (pieces) or fill_height (m), found neither")
    count = _integer(d["count"], where, f"{key}.count", 1) if "count" in d else None
    fill = _number(d["fill_height"], where, f"{key}.fill_height", "m") if "fill_height" in d else None
    fr = d.get("fractions")
    if fr is not None:
        if not isinstance(fr, list) or not fr or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0 for x in fr) \
                or sum(fr) <= 0:
            raise _fail(where, f"{key}.fractions must be numbers >= 0, not all zero (1), found {fr!r}")
        fr = tuple(float(x) for x in fr)
    spread = _number(d.get("scale_spread", 0.0), where, f"{key}.scale_spread", "1", 0.0, strict=False)
    if spread > 0.4:
        raise _fail(where, f"{key}.scale_spread must be in [0, 0.4] (relative SD), found {spread!r}")
    spec = InsertSpec(region, count, fill, _vector(d.get("velocity", (0.0, 0.0, 0.0)), where, f"{key}.velocity", "m/s"),
                      spread, fr, _number(d.get("gap", 0.0), where, f"{key}.gap", "m", 0.0, strict=False))
    try:
        lo, _ = spec.region_object().bounds()
    except Exception as exc:  # the region classes raise InputError with their own wording
        raise _fail(where, f"{key}: {exc}") from None
    if fill is not None and fill <= lo[2]:
        raise _fail(where, f"{key}.fill_height {fill:g} m is not above the region's bottom {lo[2]:g} m")
    return spec


# -- stop and output -----------------------------------------------------------------------


@dataclass(frozen=True)
class StopSpec:
    """``[stop]``: the longest simulated time and the optional early stop at rest.

    Attributes
    ----------
    time : float, s
        The run ends at this simulated time at the latest.
    rest_energy : float or None, J
        Stop early once every piece's translational kinetic energy (and rotational, with
        ``rest_rotation``) stays below this ...
    rest_hold : float, s
        ... for this long.
    rest_rotation : bool
    after_motion : bool
        Rest counts only once every wall motion has ended (each needs a ``stop``).
    """

    time: float
    rest_energy: float | None = None
    rest_hold: float = DEFAULT_REST_HOLD
    rest_rotation: bool = False
    after_motion: bool = False


def parse_stop(raw: Any, where: str) -> StopSpec:
    d = _table(raw, where, "[stop]")
    _check_keys(d, STOP_KEYS, ("time",), where, "[stop]")
    t = _number(d["time"], where, "stop.time", "s", 0.0)
    if "rest_energy" not in d and any(k in d for k in ("rest_hold", "rest_rotation", "after_motion")):
        raise _fail(where, "stop.rest_hold, rest_rotation and after_motion need stop.rest_energy (J)")
    e = _number(d["rest_energy"], where, "stop.rest_energy", "J", 0.0) if "rest_energy" in d else None
    return StopSpec(t, e, _number(d.get("rest_hold", DEFAULT_REST_HOLD), where, "stop.rest_hold", "s", 0.0),
                    _bool(d.get("rest_rotation", False), where, "stop.rest_rotation"),
                    _bool(d.get("after_motion", False), where, "stop.after_motion"))


@dataclass(frozen=True)
class OutputSpec:
    """``[output]``: which observable groups are reported (docs/scene-file.md).

    Attributes
    ----------
    report : tuple of str
        Groups among :data:`REPORT_GROUPS`.
    box : dict or None
        ``{"lo": (3,), "hi": (3,)}`` m: the box whose pieces ``count_in_box`` counts (by centre of mass).
    pile_angle : dict or None
        ``floor_z`` m, ``azimuths``, ``band_low``, ``band_high`` and an optional ``box`` (only the pieces
        whose centre of mass lies in it form the pile).
    """

    report: tuple = ("time", "kinetic_energy", "com")
    box: dict | None = None
    pile_angle: dict | None = None


def _box(raw: Any, where: str, key: str) -> dict:
    d = _table(raw, where, key)
    _check_keys(d, ("lo", "hi"), ("lo", "hi"), where, key)
    lo, hi = _vector(d["lo"], where, f"{key}.lo", "m"), _vector(d["hi"], where, f"{key}.hi", "m")
    if any(h <= l for l, h in zip(lo, hi)):
        raise _fail(where, f"{key}: hi {list(hi)} must exceed lo {list(lo)} on every axis (m)")
    return {"lo": lo, "hi": hi}


def parse_output(raw: Any, where: str) -> OutputSpec:
    d = _table(raw, where, "[output]")
    _check_keys(d, OUTPUT_KEYS, (), where, "[output]")
    box = _box(d["box"], where, "output.box") if "box" in d else None
    pile = None
    if "pile_angle" in d:
        raw_p = d["pile_angle"]
        if raw_p is True:
            raw_p = {}
        if raw_p is False:
            raw_p = None
        if raw_p is not None:
            p = _table(raw_p, where, "output.pile_angle")
            _check_keys(p, PILE_KEYS, (), where, "output.pile_angle")
            lo_b = _number(p.get("band_low", 0.15), where, "output.pile_angle.band_low", "fraction of the pile height")
            hi_b = _number(p.get("band_high", 0.85), where, "output.pile_angle.band_high", "fraction of the pile height")
            if not 0.0 <= lo_b < hi_b <= 1.0:
                raise _fail(where, f"output.pile_angle: band must satisfy 0 <= band_low < band_high <= 1, found "
                                   f"{lo_b:g}, {hi_b:g}")
            pile = {"floor_z": _number(p.get("floor_z", 0.0), where, "output.pile_angle.floor_z", "m"),
                    "azimuths": _integer(p.get("azimuths", 6), where, "output.pile_angle.azimuths", 1),
                    "band_low": lo_b, "band_high": hi_b,
                    "box": _box(p["box"], where, "output.pile_angle.box") if "box" in p else None}
    if "report" in d:
        rep = d["report"]
        if not isinstance(rep, list) or not rep:
            raise _fail(where, f"output.report must be a list of {', '.join(REPORT_GROUPS)}, found {rep!r}")
        for r in rep:
            _string(r, where, "output.report entry", REPORT_GROUPS)
        report = tuple(dict.fromkeys(rep))
        if "box" in report and box is None:
            raise _fail(where, "output.report asks for box but [output.box] (lo, hi in m) is missing")
        if "pile_angle" in report and pile is None:
            pile = {"floor_z": 0.0, "azimuths": 6, "band_low": 0.15, "band_high": 0.85, "box": None}
    else:
        report = ("time", "kinetic_energy", "com") + (("box",) if box else ()) + (("pile_angle",) if pile else ())
    return OutputSpec(report, box, pile)


# -- the whole scene -----------------------------------------------------------------------


@dataclass(frozen=True)
class SceneTables:
    """The parsed tables of a custom scene."""

    walls: tuple = ()
    insert: tuple = ()
    stop: StopSpec | None = None
    output: OutputSpec = field(default_factory=OutputSpec)


def parse_tables(doc: Mapping[str, Any], where: str, base_dir: Path | None = None) -> SceneTables:
    """Parse ``walls``, ``insert``, ``stop`` and ``output`` of a custom scene strictly.

    Parameters
    ----------
    doc : mapping
        The scene file's document (or a scene options mapping) holding the four tables.
    where : str
        Named first in every error message (the scene file's path).
    base_dir : Path or None
        Folder that relative mesh paths start from (the scene file's folder).

    Raises
    ------
    FileFormatError
        One line naming ``where`` and the key.
    """
    raw_w = doc.get("walls", [])
    raw_i = doc.get("insert", [])
    if not isinstance(raw_w, (list, tuple)) or not all(isinstance(w, (Mapping, WallSpec)) for w in raw_w):
        raise _fail(where, "walls must be an array of tables ([[walls]])")
    if not isinstance(raw_i, (list, tuple)) or not all(isinstance(w, (Mapping, InsertSpec)) for w in raw_i):
        raise _fail(where, "insert must be an array of tables ([[insert]])")
    walls = tuple(w if isinstance(w, WallSpec) else parse_wall(w, where, f"walls[{k}]", base_dir)
                  for k, w in enumerate(raw_w))
    inserts = tuple(s if isinstance(s, InsertSpec) else parse_insert(s, where, f"insert[{k}]")
                    for k, s in enumerate(raw_i))
    if not inserts:
        raise _fail(where, "a custom scene needs at least one [[insert]] table (where the pieces start)")
    for a in range(len(inserts)):
        for b in range(a):
            (lo_a, hi_a), (lo_b, hi_b) = inserts[a].bounds(), inserts[b].bounds()
            if np.all(lo_a < hi_b) and np.all(lo_b < hi_a):
                raise _fail(where, f"insert[{b}] and insert[{a}] overlap: the regions are filled independently, so "
                                   "they must not share space")
    if "stop" not in doc or doc["stop"] is None:
        raise _fail(where, "[stop] with time (the longest simulated time, s) is required")
    stop = doc["stop"] if isinstance(doc["stop"], StopSpec) else parse_stop(doc["stop"], where)
    out_raw = doc.get("output", {})
    output = out_raw if isinstance(out_raw, OutputSpec) else parse_output(out_raw if out_raw is not None else {}, where)
    if stop.after_motion:
        endless = [w.name for w in walls if w.moves and w.stop is None]
        if endless:
            raise _fail(where, f"stop.after_motion needs every motion to end, but {', '.join(endless)} has no stop time")
    for w in walls:
        if w.moves and w.start >= stop.time:
            raise _fail(where, f"wall {w.name!r}: start {w.start:g} s is not before stop.time {stop.time:g} s")
    return SceneTables(walls, inserts, stop, output)


def tables_from_file(doc: Mapping[str, Any], path: str | os.PathLike) -> dict[str, Any]:
    """Check a custom scene file's tables (errors name ``path``) and return them as scene options.

    The tables are returned as written, except that each mesh path becomes absolute (a relative one
    starts at the scene file's folder) and carries the file's SHA-256 (``sha256``), so that the run
    key changes when the mesh does and the options still read the same mesh from another folder.
    """
    import copy

    path = Path(path)
    opts = doc.get("options", {})
    clash = sorted(set(TABLES) & set(opts if isinstance(opts, Mapping) else {}))
    if clash:
        raise _fail(str(path), f"[options] has {', '.join(clash)}: put them at the top level ([[walls]], "
                               "[[insert]], [stop], [output])")
    tables = parse_tables(doc, str(path), path.parent)
    out = {k: copy.deepcopy(doc[k]) for k in TABLES if k in doc}
    for raw, spec in zip(out.get("walls", []), tables.walls):
        if spec.type == "mesh":
            raw["path"] = spec.geometry["path"]
            raw["sha256"] = spec.geometry["sha256"]
    return out
