"""The materials file (``materials.toml``): solids, walls and contact pairs, each value with provenance.

Format ``gingercal.materials``, version 1, SI units (kg/m³, Pa)::

    format = "gingercal.materials"
    format_version = 1

    [particle]
    name = "ginger"
    [particle.density]
    value = 1094.7
    command = "materials init"
    source = "published reference figures (method.md)"
    created = "2026-12-14T05:10:00Z"
    gingercal_version = "0.1.0"
    # optional: input, input_sha256, note, ci95 = [low, high], n

    [walls.steel.density] ...            # one table per wall material
    [contacts.particle-steel.restitution] ...   # one table per contact pair

Reading is strict: an unknown key, a missing value or an out-of-range value is
a :class:`~gingercal.errors.FileFormatError` naming the file and the key.
Writing is atomic; :func:`update_materials` changes only the values it is given.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import tomli_w

from gingercal._version import __version__
from gingercal.errors import FileFormatError, InputError
from gingercal.io.atomic import atomic_write_text
from gingercal.io.provenance import utc_now
from gingercal.tolerances import MODULI_CONSISTENCY_REL, POISSON_MAX

FORMAT = "gingercal.materials"
FORMAT_VERSION = 1

SOLID_PROPERTIES = ("density", "youngs_modulus", "poisson_ratio", "shear_modulus")
CONTACT_PROPERTIES = ("restitution", "sliding_friction", "rolling_friction")
#: Contact properties a pair may have; absent means 0 (``cohesion``: linear cohesion energy density, Pa).
OPTIONAL_CONTACT_PROPERTIES = ("cohesion",)
UNITS = {
    "density": "kg/m^3",
    "youngs_modulus": "Pa",
    "poisson_ratio": "1",
    "shear_modulus": "Pa",
    "restitution": "1",
    "sliding_friction": "1",
    "rolling_friction": "1",
    "cohesion": "Pa",
}

_VALUE_KEYS = {"value", "command", "source", "created", "gingercal_version", "input", "input_sha256", "note", "ci95", "n"}


@dataclass(frozen=True)
class Value:
    """One material value and where it came from.

    Attributes
    ----------
    value : float
        In SI units (see :data:`UNITS`).
    command : str
        The gingercal command that set it (``"materials init"``, ``"calibrate restitution"``).
    source : str
        Human-readable origin.
    created : str
        UTC ISO 8601 time it was set.
    gingercal_version : str
    input, input_sha256 : str or None
        The input file (bench CSV) and its hash, for calibrated values.
    note : str or None
        For example which formula produced it.
    ci95 : tuple of float or None
        95 % confidence interval of the estimate, when known.
    n : int or None
        Number of repeats behind the estimate.
    """

    value: float
    command: str
    source: str
    created: str
    gingercal_version: str = __version__
    input: str | None = None
    input_sha256: str | None = None
    note: str | None = None
    ci95: tuple[float, float] | None = None
    n: int | None = None

    def to_toml(self) -> dict[str, Any]:
        d = {k: v for k, v in dataclasses.asdict(self).items() if v is not None}
        if self.ci95 is not None:
            d["ci95"] = [float(self.ci95[0]), float(self.ci95[1])]
        return d

    def same_as(self, other: "Value") -> bool:
        """True when everything but the timestamp agrees."""
        a = dataclasses.replace(self, created="")
        b = dataclasses.replace(other, created="")
        return a == b


@dataclass(frozen=True)
class Solid:
    """A solid material: the particle or a wall."""

    name: str
    density: Value
    youngs_modulus: Value
    poisson_ratio: Value
    shear_modulus: Value


@dataclass(frozen=True)
class Contact:
    """The contact parameters of a material pair (``"particle-steel"``, ``"particle-particle"``)."""

    restitution: Value
    sliding_friction: Value
    rolling_friction: Value
    cohesion: Value | None = None  # optional: linear cohesion energy density, Pa (absent: 0)


@dataclass(frozen=True)
class Materials:
    """Everything a simulation needs to know about the materials."""

    particle: Solid
    walls: dict[str, Solid] = field(default_factory=dict)
    contacts: dict[str, Contact] = field(default_factory=dict)

    def contact(self, pair: str) -> Contact:
        """The contact of ``pair`` (``"particle-steel"``), or an InputError naming the pairs there are."""
        try:
            return self.contacts[pair]
        except KeyError:
            raise InputError(
                f"materials: no contact pair {pair!r}; the file has {', '.join(sorted(self.contacts)) or 'none'}"
            ) from None

    def warnings(self) -> list[str]:
        """Soft inconsistencies: G that does not equal E / (2 (1 + ν)) within tolerance."""
        out = []
        for label, solid in [("particle", self.particle)] + [(f"walls.{k}", v) for k, v in self.walls.items()]:
            msg = moduli_inconsistency(
                solid.youngs_modulus.value, solid.poisson_ratio.value, solid.shear_modulus.value
            )
            if msg:
                out.append(f"{label}: {msg}")
        return out


def moduli_inconsistency(E: float, nu: float, G: float, rel: float = MODULI_CONSISTENCY_REL) -> str | None:
    """A message if G differs from E / (2 (1 + ν)) by more than ``rel``, else None."""
    expected = E / (2.0 * (1.0 + nu))
    if abs(G - expected) > rel * expected:
        return (
            f"shear_modulus {G:.4g} Pa disagrees with E/(2(1+nu)) = {expected:.4g} Pa "
            f"by {100 * abs(G - expected) / expected:.1f} % (tolerance {100 * rel:.0f} %)"
        )
    return None


# -- validation -------------------------------------------------------------------------


def check_value(prop: str, v: float, where: str) -> None:
    """Raise InputError if ``v`` is outside the physical range of ``prop``.

    ``where`` names the file and key for the message.
    """
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise InputError(f"{where}: {prop} must be a finite number, found {v!r}")
    if prop in ("density", "youngs_modulus", "shear_modulus") and v <= 0:
        raise InputError(f"{where}: {prop} must be > 0 {UNITS[prop]}, found {v}")
    if prop == "poisson_ratio" and not (-1.0 < v < POISSON_MAX):
        raise InputError(f"{where}: poisson_ratio must be in (-1, {POISSON_MAX}), found {v}")
    if prop == "restitution" and not (0.0 < v <= 1.0):
        raise InputError(f"{where}: restitution must be in (0, 1], found {v}")
    if prop in ("sliding_friction", "rolling_friction") and v < 0:
        raise InputError(f"{where}: {prop} must be >= 0, found {v}")
    if prop == "cohesion" and v < 0:
        raise InputError(f"{where}: cohesion must be >= 0 Pa (0: no cohesion), found {v}")


# -- reading ----------------------------------------------------------------------------


def _fail(path: Path, msg: str) -> FileFormatError:
    return FileFormatError(f"{path}: {msg}")


def _parse_value(path: Path, key: str, prop: str, raw: Any) -> Value:
    if not isinstance(raw, dict):
        raise _fail(path, f"[{key}] must be a table with 'value' and provenance, found {type(raw).__name__}")
    unknown = set(raw) - _VALUE_KEYS
    if unknown:
        raise _fail(path, f"[{key}] has unknown key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(_VALUE_KEYS))}")
    for req in ("value", "command", "source", "created", "gingercal_version"):
        if req not in raw:
            raise _fail(path, f"[{key}] is missing '{req}'")
    try:
        check_value(prop, raw["value"], f"{path} [{key}]")
    except InputError as exc:
        raise FileFormatError(str(exc)) from None
    ci = raw.get("ci95")
    if ci is not None and (not isinstance(ci, list) or len(ci) != 2):
        raise _fail(path, f"[{key}] ci95 must be a list [low, high], found {ci!r}")
    return Value(
        value=float(raw["value"]),
        command=str(raw["command"]),
        source=str(raw["source"]),
        created=str(raw["created"]),
        gingercal_version=str(raw["gingercal_version"]),
        input=raw.get("input"),
        input_sha256=raw.get("input_sha256"),
        note=raw.get("note"),
        ci95=tuple(float(x) for x in ci) if ci is not None else None,
        n=int(raw["n"]) if raw.get("n") is not None else None,
    )


def _parse_solid(path: Path, key: str, raw: Any, name_required: bool) -> Solid:
    if not isinstance(raw, dict):
        raise _fail(path, f"[{key}] must be a table")
    allowed = set(SOLID_PROPERTIES) | {"name"}
    unknown = set(raw) - allowed
    if unknown:
        raise _fail(path, f"[{key}] has unknown key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(allowed))}")
    missing = [p for p in SOLID_PROPERTIES if p not in raw]
    if missing:
        raise _fail(path, f"[{key}] is missing {', '.join(missing)}")
    name = raw.get("name", key.split(".")[-1])
    if name_required and "name" not in raw:
        raise _fail(path, f"[{key}] is missing 'name'")
    vals = {p: _parse_value(path, f"{key}.{p}", p, raw[p]) for p in SOLID_PROPERTIES}
    return Solid(name=str(name), **vals)


def _parse_contact(path: Path, key: str, raw: Any) -> Contact:
    if not isinstance(raw, dict):
        raise _fail(path, f"[{key}] must be a table")
    allowed = CONTACT_PROPERTIES + OPTIONAL_CONTACT_PROPERTIES
    unknown = set(raw) - set(allowed)
    if unknown:
        raise _fail(path, f"[{key}] has unknown key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(allowed)}")
    missing = [p for p in CONTACT_PROPERTIES if p not in raw]
    if missing:
        raise _fail(path, f"[{key}] is missing {', '.join(missing)}")
    return Contact(**{p: _parse_value(path, f"{key}.{p}", p, raw[p]) for p in allowed if p in raw})


def parse_materials(doc: Mapping[str, Any], path: str | os.PathLike = "<materials>") -> Materials:
    """Build :class:`Materials` from a parsed TOML document, strictly."""
    path = Path(path)
    unknown = set(doc) - {"format", "format_version", "particle", "walls", "contacts"}
    if unknown:
        raise _fail(path, f"unknown top-level key(s) {', '.join(sorted(unknown))}; allowed: format, format_version, particle, walls, contacts")
    if doc.get("format") != FORMAT:
        raise _fail(path, f"'format' is {doc.get('format')!r}, expected {FORMAT!r} (is this a gingercal materials file?)")
    if doc.get("format_version") != FORMAT_VERSION:
        raise _fail(path, f"'format_version' is {doc.get('format_version')!r}, this gingercal reads version {FORMAT_VERSION}")
    if "particle" not in doc:
        raise _fail(path, "missing [particle] table")
    particle = _parse_solid(path, "particle", doc["particle"], name_required=True)
    walls_raw = doc.get("walls", {})
    if not isinstance(walls_raw, dict):
        raise _fail(path, "[walls] must be a table of wall materials")
    walls = {k: _parse_solid(path, f"walls.{k}", v, name_required=False) for k, v in walls_raw.items()}
    contacts_raw = doc.get("contacts", {})
    if not isinstance(contacts_raw, dict):
        raise _fail(path, "[contacts] must be a table of contact pairs")
    known_bodies = {"particle"} | set(walls)
    contacts = {}
    for k, v in contacts_raw.items():
        parts = k.split("-")
        if len(parts) != 2 or not set(parts) <= known_bodies:
            raise _fail(
                path,
                f'contact pair "{k}" must be "A-B" with A, B among {", ".join(sorted(known_bodies))}',
            )
        contacts[k] = _parse_contact(path, f'contacts."{k}"', v)
    return Materials(particle=particle, walls=walls, contacts=contacts)


def read_materials(path: str | os.PathLike) -> Materials:
    """Read and validate a materials file.

    Raises
    ------
    FileFormatError
        Missing or unreadable file, bad TOML, unknown or missing keys, out-of-range values.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise _fail(path, "file not found (create one with `gingercal materials init PATH`)") from None
    except IsADirectoryError:
        raise _fail(path, "is a folder, expected a materials .toml file") from None
    except OSError as exc:
        raise _fail(path, f"cannot read ({exc.strerror})") from None
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise _fail(path, "not UTF-8 text; expected a TOML materials file") from None
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, f"not valid TOML ({exc})") from None
    return parse_materials(doc, path)


# -- writing ----------------------------------------------------------------------------


def to_toml_dict(m: Materials) -> dict[str, Any]:
    """The TOML document of ``m`` (inverse of :func:`parse_materials`)."""

    def solid(s: Solid, with_name: bool) -> dict[str, Any]:
        d: dict[str, Any] = {"name": s.name} if with_name else {}
        for p in SOLID_PROPERTIES:
            d[p] = getattr(s, p).to_toml()
        return d

    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "particle": solid(m.particle, True),
        "walls": {k: solid(v, True) for k, v in m.walls.items()},
        "contacts": {k: {p: getattr(c, p).to_toml() for p in CONTACT_PROPERTIES + OPTIONAL_CONTACT_PROPERTIES
                         if getattr(c, p) is not None} for k, c in m.contacts.items()},
    }


def dumps_materials(m: Materials) -> str:
    header = (
        "# gingercal materials file: SI units (kg/m^3, Pa); every value records where it came from.\n"
        "# Edit by hand or with `gingercal calibrate ... --update`; see docs/formats.md.\n"
    )
    return header + tomli_w.dumps(to_toml_dict(m))


def write_materials(path: str | os.PathLike, m: Materials) -> Path:
    """Write ``m`` to ``path`` atomically."""
    return atomic_write_text(path, dumps_materials(m))


def default_materials(command: str = "materials init") -> Materials:
    """The default ginger / steel materials from the published reference figures (method.md).

    Particle–steel contacts are the lab's bench values; particle–particle are the
    lab's response-surface solution (e 0.416, μ 0.549, μ_r 0.450).
    """
    now = utc_now()

    def v(x: float, src: str) -> Value:
        return Value(value=x, command=command, source=src, created=now)

    pub = "published reference figures (method.md)"
    E, nu = 2.97e6, 0.46
    Es, nus = 2.06e11, 0.30
    ginger = Solid(
        name="ginger",
        density=v(1094.7, pub + ": water displacement"),
        youngs_modulus=v(E, pub + ": compression test"),
        poisson_ratio=v(nu, pub + ": compression test"),
        shear_modulus=v(E / (2 * (1 + nu)), "G = E / (2 (1 + nu)) from the published E and nu"),
    )
    steel = Solid(
        name="steel",
        density=v(7850.0, "the lab's usual steel values (method.md)"),
        youngs_modulus=v(Es, "the lab's usual steel values (method.md)"),
        poisson_ratio=v(nus, "the lab's usual steel values (method.md)"),
        shear_modulus=v(Es / (2 * (1 + nus)), "G = E / (2 (1 + nu)) from the steel E and nu"),
    )
    ps = Contact(
        restitution=v(0.439, pub + ": free-fall bench test"),
        sliding_friction=v(0.482, pub + ": tilting-plate bench test"),
        rolling_friction=v(0.308, pub + ": incline-then-flat bench test, lab formula"),
    )
    pp = Contact(
        restitution=v(0.416, pub + ": response-surface solution"),
        sliding_friction=v(0.549, pub + ": response-surface solution"),
        rolling_friction=v(0.450, pub + ": response-surface solution"),
    )
    return Materials(particle=ginger, walls={"steel": steel}, contacts={"particle-steel": ps, "particle-particle": pp})


@dataclass(frozen=True)
class Update:
    """One value to set: ``section`` is ``"particle"``, ``"walls.steel"`` or ``"contacts.particle-steel"``."""

    section: str
    prop: str
    value: Value


def apply_updates(m: Materials, updates: list[Update]) -> tuple[Materials, list[str]]:
    """Return ``m`` with ``updates`` applied and a list of what changed.

    A value identical to the stored one except for its timestamp keeps the
    stored one (so a repeated calibration changes nothing but nothing).
    """
    particle = m.particle
    walls = dict(m.walls)
    contacts = dict(m.contacts)
    changed: list[str] = []
    for u in updates:
        where = f"{u.section}.{u.prop}"
        check_value(u.prop, u.value.value, where)
        if u.section == "particle":
            if u.prop not in SOLID_PROPERTIES:
                raise InputError(f"cannot set {where}: particle properties are {', '.join(SOLID_PROPERTIES)}")
            old = getattr(particle, u.prop)
            if not old.same_as(u.value):
                particle = dataclasses.replace(particle, **{u.prop: u.value})
                changed.append(f"{where}: {old.value:.6g} -> {u.value.value:.6g}")
        elif u.section.startswith("walls."):
            name = u.section[len("walls."):]
            if name not in walls:
                raise InputError(f"cannot set {where}: no wall material {name!r} in the file")
            if u.prop not in SOLID_PROPERTIES:
                raise InputError(f"cannot set {where}: wall properties are {', '.join(SOLID_PROPERTIES)}")
            old = getattr(walls[name], u.prop)
            if not old.same_as(u.value):
                walls[name] = dataclasses.replace(walls[name], **{u.prop: u.value})
                changed.append(f"{where}: {old.value:.6g} -> {u.value.value:.6g}")
        elif u.section.startswith("contacts."):
            pair = u.section[len("contacts."):]
            if pair not in contacts:
                raise InputError(
                    f"cannot set {where}: no contact pair {pair!r} in the file (has {', '.join(sorted(contacts))})"
                )
            if u.prop not in CONTACT_PROPERTIES:
                raise InputError(f"cannot set {where}: contact properties are {', '.join(CONTACT_PROPERTIES)}")
            old = getattr(contacts[pair], u.prop)
            if not old.same_as(u.value):
                contacts[pair] = dataclasses.replace(contacts[pair], **{u.prop: u.value})
                changed.append(f"{where}: {old.value:.6g} -> {u.value.value:.6g}")
        else:
            raise InputError(f"cannot set {where}: section must be particle, walls.NAME or contacts.PAIR")
    return Materials(particle=particle, walls=walls, contacts=contacts), changed


def update_materials(path: str | os.PathLike, updates: list[Update]) -> list[str]:
    """Read ``path``, apply ``updates``, write it back atomically; return what changed.

    Nothing is written when nothing changed; other values are never touched.
    """
    m = read_materials(path)
    new, changed = apply_updates(m, updates)
    if changed:
        write_materials(path, new)
    return changed
