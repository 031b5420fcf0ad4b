"""Engine settings: a frozen dataclass of every option of the DEM engine, loaded from TOML strictly."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from gingercal.errors import FileFormatError, InputError
from gingercal.io.toml_file import read_toml

FORMAT = "gingercal.engine"
FORMAT_VERSION = 1

#: Rolling-resistance models, in the order of their integer codes in the kernels.
ROLLING_MODELS = ("cdt", "cdt_liggghts", "epsd")

#: Time-step fraction of the Rayleigh step above which a warning is recorded.
TIME_STEP_WARN_FRACTION = 0.3
#: Time-step fraction of the Rayleigh step above which the engine refuses to run.
TIME_STEP_REFUSE_FRACTION = 0.5
#: With ``parallel`` unset, the parallel kernels run from this many spheres up (benchmarks/dem.py on
#: 2 cores: 2 threads 1.9x faster than serial for 1000 spheres, 1.3x for 25 clumps of 40; 0.4-0.8x for
#: 2-7 clumps, where each thread waits for one heavy clump).
PARALLEL_MIN_SPHERES = 1000
#: From this many spheres the engine numbers the clumps in spatial order at set-up (Simulation.order):
#: neighbours in space are near in index, so each thread of the parallel kernels reads mostly the
#: data it wrote itself.  A settling S2 pile (N = 2000, two threads, both orders in one process):
#: 680-800 µs a step in the input order, 380-460 µs in spatial order (docs/engine.md).
SORT_MIN_SPHERES = 1000
#: ... and numbers them again every this many steps (at global step multiples, so that a run split into
#: calls or restarted from a checkpoint re-sorts at the same steps): particles that flow (a pile spreading
#: after the lift) scatter the set-up order, and the threads' shared cache lines come back (docs/engine.md).
SORT_INTERVAL = 1000
#: Cells a sphere of the spheres' grid (int32 each): the pair scan's grid is dense while the spheres'
#: bounding box holds at most this many cells a sphere, else hashed into as many buckets (neighbours.grid_setup).
#: 6 (8 until session 28: 8 bytes a sphere more): S2 at N = 8000 spreads to 3.9 cells a sphere, N = 2000 to 3.0.
CELLS_PER_SPHERE = 6
#: The Hertz contact at the largest expected impact speed must span at least this many steps.
MIN_STEPS_PER_CONTACT = 20
#: With ``broad_phase`` unset, the pair scan goes through the clumps' bounding spheres from this many
#: spheres a clump on average (docs/engine.md, Session 17).
BROAD_MIN_SPHERES_PER_CLUMP = 4


#: Options added after format version 1 was fixed, with the values that reproduce the plain law.
EXTENSION_DEFAULTS = {"restitution_speed_exponent": 0.0, "restitution_reference_speed": 1.0,
                      "friction_anisotropy": 1.0}


@dataclass(frozen=True)
class EngineSettings:
    """Every option of the engine (SI units).

    Attributes
    ----------
    rolling_model : str
        ``"cdt"`` (commercial constant directional torque: each body's own ω, lever arm from the
        contact point to the body's centre of mass), ``"cdt_liggghts"`` (relative ω, reduced
        radius) or ``"epsd"`` (Ai et al. 2011 elastic–plastic spring–dashpot). See
        docs/contact-law.md.
    clip_tension : bool
        Clip the total (elastic + damping) normal force at zero near separation. Off by default:
        the commercial convention, with which the achieved restitution equals the input.
    time_step_fraction : float
        Time step as a fraction of the Rayleigh step of the smallest sphere (default 0.2).
        A warning above 0.3; refused above 0.5.
    time_step : float or None
        Explicit time step, s; overrides ``time_step_fraction`` (the same warn / refuse limits
        apply to the fraction it implies).
    gravity : tuple of 3 float
        m/s².
    skin : float or None
        Verlet skin, m; None: 0.3 × the largest sphere radius.
    max_impact_speed : float
        Largest expected impact speed, m/s, for the Hertz contact-time check (the contact must
        span at least 20 steps; otherwise a warning is recorded).
    epsd_damping : float
        Viscous rolling damping of the ``epsd`` model as a fraction of critical (Ai et al.: 0.3).
    max_speed : float
        A clump faster than this (m/s) is a runaway: the run stops with SimulationError.
    check_interval : int
        Steps between NaN / runaway checks inside the compiled loop.
    parallel : bool or None
        Run the parallel kernels (True), the serial ones (False), or choose by size (None: parallel
        from 1000 spheres up, when Numba has more than one thread). Both give identical results.
    broad_phase : bool or None
        Find the sphere pairs of a neighbour rebuild through a cell grid of the clumps' bounding spheres
        (True) or of the spheres (False), or choose (None: the clumps' from 4 spheres a clump on average).
        Both give the same pair lists, hence identical results.
    restitution_speed_exponent : float
        α >= 0. With α > 0 every contact uses, for its whole duration, the restitution
        e_eff = clip(e (max(v0, 1e-3 m/s)/v_ref)^{-α}, 0.01, 0.99), v0 its normal approach speed at
        its first step of overlap. 0 (default): the constant e.
    restitution_reference_speed : float
        v_ref > 0, m/s: the impact speed at which e_eff = e (default 1).
    friction_anisotropy : float
        κ = μ_across / μ_along > 0 about each clump's long (body x) axis, with the geometric mean
        kept at μ (docs/contact-law.md). 1 (default): isotropic.
    """

    rolling_model: str = "cdt"
    clip_tension: bool = False
    time_step_fraction: float = 0.2
    time_step: float | None = None
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    skin: float | None = None
    max_impact_speed: float = 5.0
    epsd_damping: float = 0.3
    max_speed: float = 100.0
    check_interval: int = 100
    parallel: bool | None = None
    broad_phase: bool | None = None
    restitution_speed_exponent: float = 0.0
    restitution_reference_speed: float = 1.0
    friction_anisotropy: float = 1.0

    def __post_init__(self) -> None:
        where = "engine settings"
        if self.rolling_model not in ROLLING_MODELS:
            raise InputError(f"{where}: rolling_model is {self.rolling_model!r}, expected one of {', '.join(ROLLING_MODELS)}")
        if not isinstance(self.clip_tension, bool):
            raise InputError(f"{where}: clip_tension must be true or false, found {self.clip_tension!r}")
        _positive(where, "time_step_fraction", self.time_step_fraction)
        if self.time_step_fraction > TIME_STEP_REFUSE_FRACTION:
            raise InputError(
                f"{where}: time_step_fraction {self.time_step_fraction} exceeds {TIME_STEP_REFUSE_FRACTION} of the "
                "Rayleigh step: the explicit integration of the Hertz contact becomes unstable; use <= 0.3"
            )
        if self.time_step is not None:
            _positive(where, "time_step", self.time_step)
        g = tuple(self.gravity)
        if len(g) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in g):
            raise InputError(f"{where}: gravity must be 3 finite numbers (m/s^2), found {self.gravity!r}")
        object.__setattr__(self, "gravity", tuple(float(x) for x in g))
        if self.skin is not None:
            _positive(where, "skin", self.skin)
        _positive(where, "max_impact_speed", self.max_impact_speed)
        if not (0.0 <= self.epsd_damping <= 1.0):
            raise InputError(f"{where}: epsd_damping must be in [0, 1] (fraction of critical), found {self.epsd_damping}")
        _positive(where, "max_speed", self.max_speed)
        if self.parallel is not None and not isinstance(self.parallel, bool):
            raise InputError(f"{where}: parallel must be true, false or absent (auto), found {self.parallel!r}")
        if self.broad_phase is not None and not isinstance(self.broad_phase, bool):
            raise InputError(f"{where}: broad_phase must be true, false or absent (auto), found {self.broad_phase!r}")
        if not isinstance(self.check_interval, int) or self.check_interval < 1:
            raise InputError(f"{where}: check_interval must be an integer >= 1, found {self.check_interval!r}")
        a = self.restitution_speed_exponent
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a) or a < 0:
            raise InputError(f"{where}: restitution_speed_exponent must be a finite number >= 0 (0: constant "
                             f"restitution), found {a!r}")
        _positive(where, "restitution_reference_speed", self.restitution_reference_speed)
        _positive(where, "friction_anisotropy", self.friction_anisotropy)
        for name in ("restitution_speed_exponent", "restitution_reference_speed", "friction_anisotropy"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def rolling_code(self) -> int:
        """Integer code of the rolling model used by the kernels (0 cdt, 1 cdt_liggghts, 2 epsd)."""
        return ROLLING_MODELS.index(self.rolling_model)

    def to_dict(self) -> dict[str, Any]:
        """The settings as a JSON/TOML-able dict (``time_step``/``skin`` omitted when None).

        The extension options (:data:`EXTENSION_DEFAULTS`) are omitted at their defaults, so that the
        record (and the run keys hashed from it) of a run with the plain law is what it was before they
        existed; loading fills them in again.
        """
        d = dataclasses.asdict(self)
        d["gravity"] = list(self.gravity)
        return {k: v for k, v in d.items() if v is not None and not (k in EXTENSION_DEFAULTS and
                                                                        v == EXTENSION_DEFAULTS[k])}


def _positive(where: str, name: str, v: Any) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise InputError(f"{where}: {name} must be a finite number > 0, found {v!r}")


def settings_from_mapping(doc: Mapping[str, Any], path: str | os.PathLike = "<engine settings>") -> EngineSettings:
    """Build settings from a parsed TOML table; an unknown key is an error naming the file."""
    path = Path(path)
    fields = {f.name for f in dataclasses.fields(EngineSettings)}
    body = dict(doc)
    if "format" in body or "format_version" in body:
        if body.pop("format", None) != FORMAT:
            raise FileFormatError(f"{path}: 'format' is {doc.get('format')!r}, expected {FORMAT!r}")
        if body.pop("format_version", None) != FORMAT_VERSION:
            raise FileFormatError(
                f"{path}: 'format_version' is {doc.get('format_version')!r}, this gingercal reads {FORMAT_VERSION}"
            )
    unknown = set(body) - fields
    if unknown:
        raise FileFormatError(
            f"{path}: unknown engine setting(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(fields))}"
        )
    if "gravity" in body and isinstance(body["gravity"], list):
        body["gravity"] = tuple(body["gravity"])
    try:
        return EngineSettings(**body)
    except InputError as exc:
        raise FileFormatError(f"{path}: {exc}") from None
    except TypeError as exc:  # pragma: no cover - guarded by the unknown-key check
        raise FileFormatError(f"{path}: {exc}") from None


def load_settings(path: str | os.PathLike) -> EngineSettings:
    """Read engine settings from a TOML file (top-level keys, or an ``[engine]`` table).

    Raises
    ------
    FileFormatError
        Missing file, bad TOML, unknown key or out-of-range value.
    """
    path = Path(path)
    doc = read_toml(path)
    if "engine" in doc:
        extra = set(doc) - {"engine", "format", "format_version"}
        if extra:
            raise FileFormatError(f"{path}: unknown top-level key(s) {', '.join(sorted(extra))} beside [engine]")
        inner = dict(doc["engine"])
        for k in ("format", "format_version"):
            if k in doc:
                inner[k] = doc[k]
        doc = inner
    return settings_from_mapping(doc, path)
