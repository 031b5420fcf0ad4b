"""Angle of repose of one pile photograph: segmentation -> floor line -> flanks -> fits."""

from __future__ import annotations

import math
import os

import numpy as np

from gingercal.errors import InputError
from gingercal.imaging.flanks import fit_flank, split_flanks
from gingercal.imaging.floor import find_floor
from gingercal.imaging.options import MeasureOptions, PileMeasurement
from gingercal.imaging.outline import base, skyline
from gingercal.imaging.reading import read_image, to_uint8_image
from gingercal.imaging.segment import segment


def to_floor_frame(x: np.ndarray, y: np.ndarray, origin: tuple[float, float], roll_deg: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Image pixels (x right, y down) -> floor frame (u along the floor line, v up from it).

    The floor line passes through ``origin`` and rises ``roll_deg`` counter-clockwise
    as seen in the image.
    """
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    dx, dy = x - origin[0], y - origin[1]
    return dx * c - dy * s, -dx * s - dy * c


def from_floor_frame(u: np.ndarray, v: np.ndarray, origin: tuple[float, float], roll_deg: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`to_floor_frame`."""
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    return origin[0] + u * c - v * s, origin[1] - u * s - v * c


def measure_pile(image: np.ndarray, options: MeasureOptions | None = None, name: str = "<array>",
                 keep_outline: bool = False) -> PileMeasurement:
    """Measure both flank angles of one pile photographed from the front.

    Parameters
    ----------
    image
        (H, W) or (H, W, 3) uint8 photograph, BGR channel order (OpenCV's).
    options
        :class:`MeasureOptions`; defaults when ``None``.
    name
        The image's name in error messages (its path).
    keep_outline
        Keep the pile mask and skyline on the result (``outline_xy``) for an overlay.

    Returns
    -------
    PileMeasurement

    Raises
    ------
    InputError
        Blank, saturated, no pile, two piles, pile cut by the frame, flank without points.
    """
    opt = options or MeasureOptions()
    image = to_uint8_image(image, name)
    seg = segment(image, opt.threshold, opt.polarity, opt.smoothing_px, name)
    bx, by = base(seg)
    floor = find_floor(bx, by, seg.grey, seg.sigma, seg.bbox, opt.floor_roll, name)
    roll = floor.roll_deg
    origin = (floor.x0, floor.y0)
    sx, sy = skyline(seg)
    u, v = to_floor_frame(sx, sy, origin, roll)
    order = np.argsort(u, kind="stable")
    u, v = u[order], v[order]
    height, u_apex, left, right = split_flanks(u, v, opt.band)
    if height <= 0:
        raise InputError(f"{name}: no pile found above the floor line (height {height:.1f} px)")
    fl = fit_flank(u[left], v[left], "left", opt.robust, opt.seed, name)
    fr = fit_flank(u[right], v[right], "right", opt.robust, opt.seed + 1, name)
    halves = _halves(u, v, left, right, height, opt, name)
    on_floor = v >= 0.0
    width = float(u[on_floor].max() - u[on_floor].min()) if on_floor.any() else 0.0
    outline = None
    if keep_outline:
        outline = {"x": sx[order], "y": sy[order], "left": left, "right": right,
                   "mask": seg.mask, "crop": seg.crop}
    ax, _ = from_floor_frame(np.array([u_apex]), np.array([0.0]), origin, roll)
    return PileMeasurement(
        left=fl,
        right=fr,
        floor_roll_deg=roll,
        floor_source=floor.source,
        floor_origin_px=origin,
        band=opt.band,
        pile_height_px=height,
        base_width_px=width,
        apex_x_px=float(ax[0]),
        px_per_mm=opt.px_per_mm,
        threshold=seg.threshold,
        threshold_method=seg.threshold_method,
        polarity="light" if seg.light_pile else "dark",
        loose_pieces=seg.loose_pieces,
        specks=seg.specks,
        image_shape=tuple(image.shape),
        outline_xy=outline,
        halves=halves,
    )


def _halves(u: np.ndarray, v: np.ndarray, left: np.ndarray, right: np.ndarray, height: float,
            opt: MeasureOptions, name: str) -> dict:
    """Each flank fitted again over the lower and the upper half of the band (None: too few points there)."""
    mid = 0.5 * (opt.band[0] + opt.band[1]) * height
    out = {}
    for half, keep in (("lower", v <= mid), ("upper", v >= mid)):
        fits = []
        for k, (side, mask) in enumerate((("left", left), ("right", right))):
            sel = mask & keep
            try:
                fits.append(fit_flank(u[sel], v[sel], side, opt.robust, opt.seed + 2 + 2 * len(out) + k,
                                      f"{name} ({half} half of the band)"))
            except InputError:
                fits.append(None)
        out[half] = tuple(fits)
    return out


def measure_pile_file(path: str | os.PathLike, options: MeasureOptions | None = None,
                      keep_outline: bool = False) -> tuple[PileMeasurement, np.ndarray]:
    """Read one photograph and measure it; returns the measurement and the decoded image.

    Raises
    ------
    FileFormatError
        Missing, unreadable or undecodable file, or an unsupported suffix.
    InputError
        See :func:`measure_pile`.
    """
    img = read_image(path)
    return measure_pile(img, options, name=str(path), keep_outline=keep_outline), img
