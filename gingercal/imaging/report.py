"""The repose-image outputs: JSON (format ``gingercal.repose_image``) and CSV, written atomically."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any

from gingercal.imaging.batch import ImageResult, ReposeBatch
from gingercal.io.atomic import atomic_write_text, to_jsonable, write_json
from gingercal.io.provenance import provenance

FORMAT = "gingercal.repose_image"
FORMAT_VERSION = 1
CSV_FORMAT = "gingercal.repose_image.csv"

#: CSV columns, in order (angles in degrees, lengths in px or mm as the names say).
CSV_COLUMNS = [
    "path", "status", "left_deg", "left_ci95_lo", "left_ci95_hi", "right_deg", "right_ci95_lo", "right_ci95_hi",
    "mean_deg", "left_rms_px", "right_rms_px", "n_points_left", "n_points_right", "floor_roll_deg",
    "floor_source", "band_lo", "band_hi", "pile_height_px", "base_width_px", "pile_height_mm", "base_width_mm",
    "loose_pieces", "specks", "sha256", "error",
]


def image_record(r: ImageResult) -> dict[str, Any]:
    """The JSON record of one image (see docs/formats.md)."""
    rec: dict[str, Any] = {"path": str(r.path), "status": "ok" if r.ok else "failed", "error": r.error,
                           "sha256": r.sha256}
    m = r.measurement
    if m is None:
        return rec
    rec.update({
        "left_deg": m.left.angle_deg,
        "right_deg": m.right.angle_deg,
        "left_ci95": list(m.left.ci95_deg),
        "right_ci95": list(m.right.ci95_deg),
        "mean_deg": m.mean_deg,
        "floor_roll_deg": m.floor_roll_deg,
        "floor_source": m.floor_source,
        "band": list(m.band),
        "n_points_left": m.left.n_points,
        "n_points_right": m.right.n_points,
        "n_effective_left": m.left.n_effective,
        "n_effective_right": m.right.n_effective,
        "left_rms_px": m.left.rms_px,
        "right_rms_px": m.right.rms_px,
        "left_fit": {"slope": m.left.slope, "intercept_px": m.left.intercept, "u_range_px": list(m.left.x_range_px)},
        "right_fit": {"slope": m.right.slope, "intercept_px": m.right.intercept,
                      "u_range_px": list(m.right.x_range_px)},
        "floor_origin_px": list(m.floor_origin_px),
        "apex_x_px": m.apex_x_px,
        "pile_height_px": m.pile_height_px,
        "base_width_px": m.base_width_px,
        "px_per_mm": m.px_per_mm,
        "pile_height_mm": m.pile_height_mm,
        "base_width_mm": m.base_width_mm,
        "threshold": m.threshold,
        "threshold_method": m.threshold_method,
        "polarity": m.polarity,
        "loose_pieces": m.loose_pieces,
        "specks": m.specks,
        "width_px": m.image_shape[1],
        "height_px": m.image_shape[0],
        "overlay": str(r.overlay) if r.overlay else None,
        "halves": _halves_record(m),
    })
    return rec


def _halves_record(m) -> dict[str, Any]:
    """``{"lower": {...}, "upper": {...}}``: the flank angles over each half of the band (null: too few points)."""
    lo, hi = m.band
    mid = 0.5 * (lo + hi)
    out = {}
    for half, band in (("lower", [lo, mid]), ("upper", [mid, hi])):
        left, right = m.halves.get(half, (None, None))
        mean = m.half_deg(half)
        out[half] = {"band": band, "left_deg": None if left is None else left.angle_deg,
                     "right_deg": None if right is None else right.angle_deg,
                     "mean_deg": None if math.isnan(mean) else mean}
    return out


def _provenance(batch: ReposeBatch) -> dict[str, Any]:
    inputs = {f"image_{i:03d}": r.path for i, r in enumerate(batch.images) if r.sha256 is not None}
    params = batch.options.as_dict()
    return provenance("repose-image", inputs=inputs, parameters=params)


def to_document(batch: ReposeBatch) -> dict[str, Any]:
    """The whole JSON document: format, version, provenance, images, summary."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "provenance": _provenance(batch),
        "units": {"angles": "deg", "lengths": "px unless the name ends in _mm"},
        "images": [image_record(r) for r in batch.images],
        "summary": batch.summary,
    }


def write_json_report(path: str | os.PathLike, batch: ReposeBatch) -> Path:
    """Write the JSON document atomically."""
    return write_json(path, to_document(batch))


def csv_text(batch: ReposeBatch) -> str:
    """The CSV: two ``#`` header lines (format, version, provenance as JSON) then one row per image."""
    buf = io.StringIO()
    prov = to_jsonable(_provenance(batch))
    buf.write(f"# format={CSV_FORMAT} format_version={FORMAT_VERSION}\n")
    buf.write("# provenance=" + json.dumps(prov, separators=(",", ":")) + "\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in batch.images:
        rec = image_record(r)
        row = dict(rec)
        if r.ok:
            row["left_ci95_lo"], row["left_ci95_hi"] = rec["left_ci95"]
            row["right_ci95_lo"], row["right_ci95_hi"] = rec["right_ci95"]
            row["band_lo"], row["band_hi"] = rec["band"]
        w.writerow(["" if row.get(c) is None else (f"{row[c]:.6g}" if isinstance(row[c], float) else row[c])
                    for c in CSV_COLUMNS])
    return buf.getvalue()


def write_csv_report(path: str | os.PathLike, batch: ReposeBatch) -> Path:
    """Write the CSV atomically."""
    return atomic_write_text(path, csv_text(batch))
