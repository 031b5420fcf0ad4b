"""Front-view orthographic rendering of a pile of spheres to a greyscale "lab photo" with a known pixel scale.

Conventions (see ``docs/scenes.md``): world frame z up, SI units.  The camera
looks horizontally; at azimuth 0 it stands on the -y side looking along +y with
+x to the right of the image, and a positive azimuth turns it counter-clockwise
(seen from above) about the vertical axis through the pile centre.  The view is
orthographic, so one pixel is the same length everywhere: ``px_per_mm`` is
exact, and a flank's slope in the image is its slope in the world.  The floor
is seen edge-on as a line; below it the floor's front face is drawn (the part of
any sphere below the floor is hidden by it).
"""

from __future__ import annotations

import logging
import math
import os
import json
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gingercal.errors import InputError
from gingercal.scenes.kernels_render import _zbuffer_spheres

log = logging.getLogger(__name__)

RENDER_FORMAT = "gingercal.render"
RENDER_FORMAT_VERSION = 1

#: Default grey levels per polarity: (ground, floor face, pile in full shadow, pile fully lit).
#: The darkest pile level stays above the lightest background level (and the reverse for
#: "dark"), so a global threshold separates the pile however a sphere is lit.
TONES = {
    "light": (45.0, 80.0, 125.0, 235.0),
    "dark": (215.0, 180.0, 30.0, 115.0),
}

#: Largest fraction of the rows above the floor line the tallest object may take when the
#: scale is chosen automatically (the rest is headroom, as a photographer would leave).
MAX_HEIGHT_FRACTION = 0.9


def view_axes(azimuth_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The camera's horizontal axes for a viewing azimuth.

    Returns
    -------
    right, forward : (3,) float64
        ``right`` points to the right of the image; ``forward`` is the viewing
        direction (into the scene).  Up is +z, and ``right x up = -forward``.
    """
    a = math.radians(float(azimuth_deg))
    right = np.array([math.cos(a), math.sin(a), 0.0])
    forward = np.array([-math.sin(a), math.cos(a), 0.0])
    return right, forward


@dataclass(frozen=True)
class RenderOptions:
    """How a pile is photographed.

    Attributes
    ----------
    width, height : int, px
        Image size; default 4000 x 3000, the lab photo of method.md.
    azimuth_deg : float, degrees
        Viewing azimuth about the vertical axis (see the module docstring).
    px_per_mm : float or None
        Pixel scale.  ``None``: chosen so that the pile's horizontal extent
        (``2 max(|xy - centre| + r)``, the same for every azimuth) fills
        ``fill_fraction`` of the width, reduced if the tallest sphere would
        not fit under the top edge.
    fill_fraction : float
        Fraction of the width the pile fills when the scale is automatic (0.5, method.md).
    floor_row_fraction : float
        Height of the floor line in the image, as a fraction of the image height from the top.
    centre_xy : (2,) float or None, m
        World point on the image's centre column.  ``None``: the volume-weighted
        mean of the sphere centres (``r^3`` weights).
    polarity : {"light", "dark"}
        ``"light"``: a light pile on a darker ground (default); ``"dark"``: the reverse.
    tones : (4,) float or None, grey levels
        ``(ground, floor face, pile shadowed, pile lit)``; ``None``: :data:`TONES` of the polarity.
    draw_floor : bool
        Draw the floor's face below the floor line in its own tone (else the ground tone).
    light : (3,) float
        Light direction in the camera frame (right, up, towards the viewer), normalised;
        fixed to the camera so that every azimuth is lit alike.
    ambient : float
        Share of the pile tone range that is not Lambert-shaded; 0 gives the full range.
    texture : float, grey levels
        Standard deviation of a smooth random texture on the ground and floor (0: flat).
    texture_scale_px : float, px
        Correlation length of the texture.
    noise_sigma : float, grey levels
        Per-pixel sensor noise over the whole image (0: none).
    seed : int
        Seed of the texture and the noise.
    """

    width: int = 4000
    height: int = 3000
    azimuth_deg: float = 0.0
    px_per_mm: float | None = None
    fill_fraction: float = 0.5
    floor_row_fraction: float = 0.8
    centre_xy: tuple[float, float] | None = None
    polarity: str = "light"
    tones: tuple[float, float, float, float] | None = None
    draw_floor: bool = True
    light: tuple[float, float, float] = (-0.35, 0.55, 0.76)
    ambient: float = 0.0
    texture: float = 0.0
    texture_scale_px: float = 40.0
    noise_sigma: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 8 or v > 20000:
                raise InputError(f"render option {name}: found {v!r}, expected an integer 8..20000 px")
        if not math.isfinite(self.azimuth_deg):
            raise InputError(f"render option azimuth_deg: found {self.azimuth_deg}, expected a finite angle")
        if self.px_per_mm is not None and not (math.isfinite(self.px_per_mm) and self.px_per_mm > 0):
            raise InputError(f"render option px_per_mm: found {self.px_per_mm}, expected a finite number > 0")
        if not (0.0 < self.fill_fraction <= 1.0):
            raise InputError(f"render option fill_fraction: found {self.fill_fraction}, expected 0 < f <= 1")
        if not (0.05 <= self.floor_row_fraction <= 1.0):
            raise InputError(f"render option floor_row_fraction: found {self.floor_row_fraction}, "
                             "expected 0.05..1")
        if self.polarity not in TONES:
            raise InputError(f"render option polarity: found {self.polarity!r}, expected 'light' or 'dark'")
        if self.tones is not None and (len(self.tones) != 4 or not all(0 <= t <= 255 for t in self.tones)):
            raise InputError(f"render option tones: found {self.tones!r}, expected 4 grey levels 0..255")
        lv = np.asarray(self.light, dtype=float)
        if lv.shape != (3,) or not np.all(np.isfinite(lv)) or np.linalg.norm(lv) == 0:
            raise InputError(f"render option light: found {self.light!r}, expected a non-zero 3-vector")
        if not (0.0 <= self.ambient <= 1.0):
            raise InputError(f"render option ambient: found {self.ambient}, expected 0..1")
        for name in ("texture", "noise_sigma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"render option {name}: found {v}, expected a grey-level SD >= 0")
        if not (math.isfinite(self.texture_scale_px) and self.texture_scale_px >= 1):
            raise InputError(f"render option texture_scale_px: found {self.texture_scale_px}, expected >= 1 px")

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class RenderedImage:
    """One rendered view and the geometry that maps the world onto it.

    Attributes
    ----------
    image : (H, W) uint8
        Greyscale picture.
    mask : (H, W) bool
        Pixels showing a sphere (above the floor line).
    px_per_mm : float
        Pixel scale (exact: the view is orthographic).
    azimuth_deg : float
    floor_row : float, px
        Image y of the floor line (continuous coordinates: pixel row i spans [i, i + 1)).
    centre_col : float, px
        Image x of the vertical through ``centre_xy``.
    centre_xy : (2,) float64, m
    floor_z : float, m
    options : RenderOptions
    """

    image: np.ndarray = field(repr=False)
    mask: np.ndarray = field(repr=False)
    px_per_mm: float
    azimuth_deg: float
    floor_row: float
    centre_col: float
    centre_xy: np.ndarray
    floor_z: float
    options: RenderOptions = field(repr=False)

    def world_to_pixel(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) world points, m -> (n, 2) continuous image coordinates ``(x right, y down)``, px."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        right, _ = view_axes(self.azimuth_deg)
        k = self.px_per_mm * 1000.0
        u = (p[:, :2] - self.centre_xy) @ right[:2]
        return np.stack([self.centre_col + u * k, self.floor_row - (p[:, 2] - self.floor_z) * k], axis=1)

    def metadata(self) -> dict[str, Any]:
        """JSON-able description of the view (everything but the pixels)."""
        return {
            "format": RENDER_FORMAT,
            "format_version": RENDER_FORMAT_VERSION,
            "width_px": int(self.image.shape[1]),
            "height_px": int(self.image.shape[0]),
            "px_per_mm": float(self.px_per_mm),
            "azimuth_deg": float(self.azimuth_deg),
            "floor_row_px": float(self.floor_row),
            "centre_col_px": float(self.centre_col),
            "centre_xy_m": [float(v) for v in self.centre_xy],
            "floor_z_m": float(self.floor_z),
            "polarity": self.options.polarity,
            "options": self.options.as_dict(),
        }


def check_spheres(centres: Any, radii: Any, what: str = "spheres") -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert sphere arrays: (n, 3) float64 centres (m) and (n,) float64 radii (m > 0)."""
    c = np.asarray(centres, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3:
        raise InputError(f"{what}: centres have shape {c.shape}, expected (n, 3)")
    if r.shape != (c.shape[0],):
        raise InputError(f"{what}: radii have shape {r.shape}, expected ({c.shape[0]},) to match the centres")
    if c.shape[0] == 0:
        raise InputError(f"{what}: no spheres given, expected at least one")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))):
        raise InputError(f"{what}: centres or radii contain NaN or infinity, expected finite values")
    if np.any(r <= 0):
        raise InputError(f"{what}: {int(np.sum(r <= 0))} radii are <= 0, expected radii > 0 m")
    return np.ascontiguousarray(c), np.ascontiguousarray(r)


def pile_centre(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(2,) float64 m: volume-weighted mean of the sphere centres in the horizontal plane."""
    w = radii ** 3
    return (centres[:, :2] * w[:, None]).sum(axis=0) / w.sum()


def auto_px_per_mm(centres: np.ndarray, radii: np.ndarray, floor_z: float, options: RenderOptions,
                   centre_xy: np.ndarray) -> float:
    """The automatic scale of :class:`RenderOptions` (``px_per_mm=None``), px/mm.

    Independent of the azimuth, so every view of one pile shares the scale.
    """
    reach = float(np.max(np.hypot(centres[:, 0] - centre_xy[0], centres[:, 1] - centre_xy[1]) + radii))
    k = options.fill_fraction * options.width / (2.0 * reach)  # px per m
    top = float(np.max(centres[:, 2] + radii)) - floor_z
    rows_above = options.floor_row_fraction * options.height
    if top > 0 and k * top > MAX_HEIGHT_FRACTION * rows_above:
        log.info("render: scale reduced from %.4g to fit a %.3f m tall object under the top edge",
                 k / 1000, top)
        k = MAX_HEIGHT_FRACTION * rows_above / top
    return k / 1000.0


def _smooth_noise(shape: tuple[int, int], scale_px: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-SD random field with correlation length ~``scale_px``: coarse white noise, cubic upsampling."""
    import cv2

    h, w = shape
    gh, gw = max(2, int(math.ceil(h / scale_px)) + 1), max(2, int(math.ceil(w / scale_px)) + 1)
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    fine = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    # The SD of a subsample is enough to normalise (float32 throughout: 12 Mpx images).
    sd = float(fine[::7, ::7].std())
    if sd > 0:
        fine *= np.float32(1.0 / sd)
    return fine


def render_spheres(centres: Any, radii: Any, floor_z: float = 0.0, options: RenderOptions | None = None,
                   **overrides: Any) -> RenderedImage:
    """Render spheres seen from the front, orthographically, as a greyscale photo of a pile.

    Parameters
    ----------
    centres : (n, 3) float64, m
        Sphere centres, world frame, z up.
    radii : (n,) float64, m
    floor_z : float, m
        Height of the floor.
    options : RenderOptions, optional
        Defaults when ``None``; keyword ``overrides`` replace single fields
        (``render_spheres(c, r, azimuth_deg=45)``).

    Returns
    -------
    RenderedImage
        The picture, its sphere mask and the view geometry (``px_per_mm`` etc.).

    Notes
    -----
    A z-buffer kernel keeps the front-most sphere surface of every pixel and
    shades it by Lambert's law with a light fixed to the camera:
    ``grey = dark + (lit - dark) * (ambient + (1 - ambient) max(0, n . l))``.
    """
    opt = options or RenderOptions()
    if overrides:
        try:
            opt = replace(opt, **overrides)
        except TypeError as exc:
            raise InputError(f"render_spheres: {exc}") from exc
    c, r = check_spheres(centres, radii)
    if not math.isfinite(floor_z):
        raise InputError(f"render_spheres: floor_z is {floor_z}, expected a finite height in m")
    centre_xy = pile_centre(c, r) if opt.centre_xy is None else np.asarray(opt.centre_xy, dtype=np.float64)
    if centre_xy.shape != (2,) or not np.all(np.isfinite(centre_xy)):
        raise InputError(f"render option centre_xy: found {opt.centre_xy!r}, expected two finite numbers (m)")
    ppmm = opt.px_per_mm if opt.px_per_mm is not None else auto_px_per_mm(c, r, floor_z, opt, centre_xy)
    k = ppmm * 1000.0
    W, H = int(opt.width), int(opt.height)
    floor_row = opt.floor_row_fraction * H
    centre_col = 0.5 * W
    right, forward = view_axes(opt.azimuth_deg)

    rel = c[:, :2] - centre_xy
    px = np.ascontiguousarray(centre_col + (rel @ right[:2]) * k)
    py = np.ascontiguousarray(floor_row - (c[:, 2] - floor_z) * k)
    dc = np.ascontiguousarray((c[:, :2] @ forward[:2]) * k)
    rp = np.ascontiguousarray(r * k)
    light = np.asarray(opt.light, dtype=np.float64)
    light = light / np.linalg.norm(light)

    depth = np.full((H, W), np.inf)
    shade = np.zeros((H, W), dtype=np.float32)  # 12 Mpx buffers: keep them small
    owner = np.full((H, W), -1, dtype=np.int32)
    _zbuffer_spheres(px, py, dc, rp, float(light[0]), float(light[1]), float(light[2]), depth, shade, owner)

    ground, floor_tone, dark, lit = opt.tones if opt.tones is not None else TONES[opt.polarity]
    below = (np.arange(H) + 0.5) > floor_row  # rows whose centres lie below the floor line
    mask = owner >= 0
    mask[below] = False
    img = np.full((H, W), ground, dtype=np.float32)
    if opt.draw_floor:
        img[below] = floor_tone
    rng = np.random.default_rng(opt.seed)
    if opt.texture > 0:
        img += np.float32(opt.texture) * _smooth_noise((H, W), opt.texture_scale_px, rng)
    f = opt.ambient + (1.0 - opt.ambient) * shade[mask]
    img[mask] = dark + (lit - dark) * f
    if opt.noise_sigma > 0:
        img += np.float32(opt.noise_sigma) * rng.standard_normal((H, W), dtype=np.float32)
    image = np.clip(np.rint(img, out=img), 0, 255, out=img).astype(np.uint8)
    log.debug("render: %d spheres, %dx%d px, %.4g px/mm, azimuth %.1f deg", c.shape[0], W, H, ppmm,
              opt.azimuth_deg)
    return RenderedImage(image=image, mask=mask, px_per_mm=float(ppmm), azimuth_deg=float(opt.azimuth_deg),
                         floor_row=float(floor_row), centre_col=float(centre_col), centre_xy=centre_xy,
                         floor_z=float(floor_z), options=opt)


def render_views(centres: Any, radii: Any, floor_z: float = 0.0, azimuths_deg: Any = (0.0, 45.0, 90.0, 135.0),
                 options: RenderOptions | None = None) -> list[RenderedImage]:
    """Render one pile from several azimuths with one shared scale and centre (see :func:`render_spheres`)."""
    opt = options or RenderOptions()
    c, r = check_spheres(centres, radii)
    centre = pile_centre(c, r) if opt.centre_xy is None else np.asarray(opt.centre_xy, dtype=np.float64)
    ppmm = opt.px_per_mm if opt.px_per_mm is not None else auto_px_per_mm(c, r, floor_z, opt, centre)
    base = replace(opt, px_per_mm=ppmm, centre_xy=(float(centre[0]), float(centre[1])))
    return [render_spheres(c, r, floor_z, replace(base, azimuth_deg=float(a))) for a in azimuths_deg]


def write_render_png(path: str | os.PathLike, rendered: RenderedImage, provenance: dict | None = None) -> None:
    """Write a rendered view as an 8-bit greyscale PNG, atomically.

    The PNG carries its description in text chunks: ``format``,
    ``format_version``, ``px_per_mm``, ``azimuth_deg`` and ``gingercal`` (the
    whole :meth:`RenderedImage.metadata` plus ``provenance``, as JSON), so the
    scale travels with the picture.
    """
    import io

    from PIL import Image, PngImagePlugin

    from gingercal.io.atomic import atomic_write_bytes, to_jsonable

    meta = rendered.metadata()
    if provenance is not None:
        meta["provenance"] = provenance
    info = PngImagePlugin.PngInfo()
    info.add_text("format", RENDER_FORMAT)
    info.add_text("format_version", str(RENDER_FORMAT_VERSION))
    info.add_text("px_per_mm", repr(float(rendered.px_per_mm)))
    info.add_text("azimuth_deg", repr(float(rendered.azimuth_deg)))
    info.add_text("gingercal", json.dumps(to_jsonable(meta), sort_keys=True))
    buf = io.BytesIO()
    Image.fromarray(rendered.image, mode="L").save(buf, format="PNG", pnginfo=info, compress_level=6)
    atomic_write_bytes(path, buf.getvalue())


def read_render_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The ``gingercal`` text chunk of a PNG written by :func:`write_render_png`.

    Raises
    ------
    FileFormatError
        If the file is not a PNG of format ``gingercal.render``.
    """
    from PIL import Image, UnidentifiedImageError

    from gingercal.errors import FileFormatError

    try:
        with Image.open(path) as im:
            text = dict(getattr(im, "text", {}) or {})
    except FileNotFoundError as exc:
        raise FileFormatError(f"{path}: file not found") from exc
    except (OSError, UnidentifiedImageError) as exc:
        raise FileFormatError(f"{path}: cannot read as an image ({exc})") from exc
    if text.get("format") != RENDER_FORMAT:
        raise FileFormatError(f"{path}: PNG text 'format' is {text.get('format')!r}, expected {RENDER_FORMAT!r}")
    if text.get("format_version") != str(RENDER_FORMAT_VERSION):
        raise FileFormatError(f"{path}: PNG text 'format_version' is {text.get('format_version')!r}, "
                              f"expected '{RENDER_FORMAT_VERSION}'")
    try:
        return json.loads(text["gingercal"])
    except (KeyError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{path}: PNG text 'gingercal' is missing or not JSON") from exc


def draw_profile_overlay(rendered: RenderedImage, x: Any, h: Any, fits: Any, band: tuple[float, float],
                         height: float, title: str = "", lines: Any = ()) -> np.ndarray:
    """(H', W', 3) uint8 BGR picture of observable (a) drawn on a rendered view, at most 1600 px wide.

    Draws the outline of the settled sphere positions ``h(x)`` seen from the view's azimuth (cyan),
    its columns inside the fitted band on each flank (green left, orange right), the floor (yellow),
    the band's limits (dashed magenta) and the fitted flank lines (red), with their angles.

    Parameters
    ----------
    rendered : RenderedImage
        The view the profile was taken from (same azimuth and centre).
    x, h : (k,) float64, m
        Profile columns across the view (from the vertical through ``rendered.centre_xy``) and outline
        heights above the floor (:class:`gingercal.scenes.profile.PileProfile`).
    fits : sequence of ProfileFlankFit
        The left and right fits of this profile (``slope``, ``intercept`` in m, ``x_range`` m, ``angle_deg``).
    band : (low, high)
        Fitted band, fractions of ``height``.
    height : float, m
        Pile height the band refers to.
    lines : sequence of str
        Extra text lines under the title.
    """
    import cv2

    from gingercal.imaging.overlay import OVERLAY_MAX_WIDTH
    from gingercal.imaging.overlay import _label as _text  # the photo overlays' look: text on a darkened box

    img = rendered.image
    H, W = img.shape[:2]
    s = min(1.0, OVERLAY_MAX_WIDTH / W)
    base = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    out = cv2.resize(base, (int(round(W * s)), int(round(H * s))), interpolation=cv2.INTER_AREA) if s < 1 else base
    k = rendered.px_per_mm * 1000.0 * s  # overlay px per m
    col0, row0 = rendered.centre_col * s, rendered.floor_row * s
    thick = max(1, int(round(out.shape[1] / 800)))

    def px(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.rint(np.column_stack([col0 + u * k, row0 - v * k]) * 16.0).astype(np.int32).reshape(-1, 1, 2)

    x = np.asarray(x, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    cv2.line(out, (0, int(round(row0))), (out.shape[1] - 1, int(round(row0))), (0, 230, 255), thick, cv2.LINE_AA)
    cv2.polylines(out, [px(x, h)], False, (255, 255, 0), thick, cv2.LINE_AA, shift=4)
    colours = {"left": (80, 220, 60), "right": (0, 150, 255)}
    for f in fits:
        sel = (x >= f.x_range[0]) & (x <= f.x_range[1])
        if sel.any():
            cv2.polylines(out, [px(x[sel], h[sel])], False, colours.get(f.side, (255, 255, 255)), thick + 1,
                          cv2.LINE_AA, shift=4)
    span = x[h > 0] if np.any(h > 0) else x
    for frac in band:
        u = np.linspace(float(span.min()), float(span.max()), 41)
        for i in range(0, 40, 2):
            cv2.polylines(out, [px(u[i:i + 2], np.full(2, frac * height))], False, (255, 0, 255), thick,
                          cv2.LINE_AA, shift=4)
    for f in fits:
        vv = np.array([(band[0] - 0.08) * height, (band[1] + 0.08) * height])
        uu = (vv - f.intercept) / f.slope if f.slope != 0 else np.array(f.x_range, dtype=float)
        cv2.polylines(out, [px(uu, vv)], False, (40, 40, 255), thick + 1, cv2.LINE_AA, shift=4)
        u_lab = f.x_range[0] if f.side == "left" else f.x_range[1]
        org = px(np.array([u_lab]), np.array([0.55 * height]))[0, 0] / 16.0
        dx = -int(260 * out.shape[1] / 1600) if f.side == "left" else int(20 * out.shape[1] / 1600)
        _text(out, f"{f.side[0].upper()} {f.angle_deg:.2f} deg", (int(org[0]) + dx, int(org[1])),
              0.9 * out.shape[1] / 1600, colours.get(f.side, (255, 255, 255)))
    y = int(40 * out.shape[1] / 1600)
    for line in [title, *lines]:
        if line:
            _text(out, line, (int(16 * out.shape[1] / 1600), y), 0.8 * out.shape[1] / 1600, (255, 255, 255))
            y += int(36 * out.shape[1] / 1600)
    return out

