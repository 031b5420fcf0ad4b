"""Options of the pile measurement and the result types it returns."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from gingercal.errors import InputError

#: Threshold methods by name; a number in [0, 255] is a manual threshold.
THRESHOLD_METHODS = ("otsu", "adaptive")
POLARITIES = ("auto", "light", "dark")
ROBUST_METHODS = ("none", "huber", "ransac")


@dataclass(frozen=True)
class MeasureOptions:
    """Every setting of :func:`gingercal.imaging.measure.measure_pile`.

    Attributes
    ----------
    band
        ``(lo, hi)``: fractions of the pile height above the floor line between
        which each flank is fitted; excludes the toe (below ``lo``) and the apex
        cap (above ``hi``).  Default ``(0.15, 0.85)``, see docs/repose-image.md.
    threshold
        ``"otsu"`` (default), ``"adaptive"`` (local mean, for strongly uneven
        light) or a grey level in [0, 255] as a float.
    polarity
        ``"auto"`` (the class that dominates the top of the frame is the ground),
        ``"light"`` (pile lighter than its ground) or ``"dark"``.
    floor_roll
        ``"auto"`` (detect the floor line), or the camera roll in degrees as a
        float (``0.0``: the floor is the image's horizontal through the pile base).
    robust
        ``"none"`` (ordinary least squares), ``"huber"`` (iteratively reweighted,
        Huber k = 1.345 on a MAD scale) or ``"ransac"``.
    px_per_mm
        Image scale, pixels per millimetre, or ``None`` (no lengths in mm).
    smoothing_px
        Standard deviation of the Gaussian smoothing before thresholding, pixels
        at 4000 px width (scaled with the image).
    seed
        Seed of the RANSAC sampler.
    """

    band: tuple[float, float] = (0.15, 0.85)
    threshold: str | float = "otsu"
    polarity: str = "auto"
    floor_roll: str | float = "auto"
    robust: str = "none"
    px_per_mm: float | None = None
    smoothing_px: float = 1.5
    seed: int = 0

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.band)
        if not (0.0 <= lo < hi <= 1.0):
            raise InputError(f"option --band: found {lo} {hi}, expected 0 <= LO < HI <= 1 (fractions of pile height)")
        if hi - lo < 0.2:
            raise InputError(f"option --band: found {lo} {hi}, expected HI - LO >= 0.2 so that a flank has points to fit")
        object.__setattr__(self, "band", (lo, hi))
        object.__setattr__(self, "threshold", parse_threshold(self.threshold))
        if self.polarity not in POLARITIES:
            raise InputError(f"option --polarity: found {self.polarity!r}, expected one of {', '.join(POLARITIES)}")
        object.__setattr__(self, "floor_roll", parse_floor_roll(self.floor_roll))
        if self.robust not in ROBUST_METHODS:
            raise InputError(f"option --robust: found {self.robust!r}, expected one of {', '.join(ROBUST_METHODS)}")
        if self.px_per_mm is not None and not (math.isfinite(self.px_per_mm) and self.px_per_mm > 0):
            raise InputError(f"option --px-per-mm: found {self.px_per_mm}, expected a finite number > 0")
        if not (math.isfinite(self.smoothing_px) and self.smoothing_px >= 0):
            raise InputError(f"option smoothing_px: found {self.smoothing_px}, expected >= 0")

    def as_dict(self) -> dict[str, Any]:
        """The options as JSON-able values (for provenance)."""
        d = dataclasses.asdict(self)
        d["band"] = list(self.band)
        return d


def parse_threshold(value: str | float) -> str | float:
    """``"otsu"``, ``"adaptive"`` or a grey level in [0, 255]; anything else is an :class:`InputError`."""
    if isinstance(value, str) and value.strip().lower() in THRESHOLD_METHODS:
        return value.strip().lower()
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"option --threshold: found {value!r}, expected otsu, adaptive or a grey level 0-255") from None
    if not (0.0 <= v <= 255.0):
        raise InputError(f"option --threshold: found {v}, expected a grey level in [0, 255]")
    return v


def parse_floor_roll(value: str | float) -> str | float:
    """``"auto"`` or a roll angle in degrees within ±10°."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"option --floor-roll: found {value!r}, expected auto or an angle in degrees") from None
    if not (math.isfinite(v) and abs(v) <= 10.0):
        raise InputError(f"option --floor-roll: found {v}, expected auto or an angle within ±10 degrees")
    return v


@dataclass(frozen=True)
class FlankFit:
    """The straight-line fit of one flank, in the floor frame (x along the floor, y up, pixels).

    Attributes
    ----------
    angle_deg
        Angle of repose of the flank, degrees (positive, from the floor).
    ci95_deg
        95 % confidence interval of the angle, degrees, from the slope's
        standard error corrected for the correlation of neighbouring outline
        points.
    slope, intercept
        ``y = intercept + slope * x`` in the floor frame, pixels.
    rms_px
        Root-mean-square residual of the points used, pixels (vertical).
    n_points
        Outline points inside the band (inliers only for RANSAC).
    n_effective
        Effective number of independent points after the correlation correction.
    x_range_px
        ``(x_min, x_max)`` of the points used, floor frame.
    """

    angle_deg: float
    ci95_deg: tuple[float, float]
    slope: float
    intercept: float
    rms_px: float
    n_points: int
    n_effective: float
    x_range_px: tuple[float, float]


@dataclass(frozen=True)
class PileMeasurement:
    """Everything measured on one pile photograph.

    Lengths are pixels unless the name ends in ``_mm``; angles in degrees.
    ``floor_origin_px`` and ``floor_roll_deg`` define the floor frame: its
    origin is a point of the floor line in image coordinates (x right, y down)
    and its x axis is the floor line, rolled ``floor_roll_deg`` counter-clockwise
    as seen in the image.
    """

    left: FlankFit
    right: FlankFit
    floor_roll_deg: float
    floor_source: str
    floor_origin_px: tuple[float, float]
    band: tuple[float, float]
    pile_height_px: float
    base_width_px: float
    apex_x_px: float
    px_per_mm: float | None
    threshold: float
    threshold_method: str
    polarity: str
    loose_pieces: int
    specks: int
    image_shape: tuple[int, ...]
    outline_xy: Any = field(repr=False, compare=False, default=None)
    halves: dict = field(default_factory=dict)
    """``{"lower": (left, right), "upper": (left, right)}``: each flank fitted again over the lower and the upper
    half of the band (:class:`FlankFit`, or ``None`` where the half has too few points) -- where on the pile's
    height a flank steepens or flattens (a concave or convex flank has one angle for the band, two here)."""

    @property
    def pile_height_mm(self) -> float | None:
        return None if self.px_per_mm is None else self.pile_height_px / self.px_per_mm

    @property
    def base_width_mm(self) -> float | None:
        return None if self.px_per_mm is None else self.base_width_px / self.px_per_mm

    @property
    def mean_deg(self) -> float:
        """Mean of the two flank angles, degrees."""
        return 0.5 * (self.left.angle_deg + self.right.angle_deg)

    def half_deg(self, half: str) -> float:
        """Mean of the two flanks' angles over the ``"lower"`` or ``"upper"`` half of the band (NaN where a flank
        has too few points in that half)."""
        fits = self.halves.get(half, (None, None))
        if any(f is None for f in fits):
            return float("nan")
        return 0.5 * (fits[0].angle_deg + fits[1].angle_deg)
