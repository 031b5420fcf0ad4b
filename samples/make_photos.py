"""Make the synthetic sample pile photographs in samples/photos/ (seeded; rerunning gives identical files).

Usage::

    .venv/bin/python samples/make_photos.py [--out samples/photos]

These are NOT photographs of a real pile.  The lab published the mean angle of
repose (28.60 deg over 30 repeats) but no photos, so each image is drawn by
gingercal's synthetic pile renderer (``gingercal.imaging.synthetic``, the one
the repose-image tests use): irregular ginger-sized pieces laid along two
flanks whose design angles are seeded normal draws around 29.5 deg (SD 1.2 deg,
each flank on its own, as real piles are asymmetric), a few loose pieces on the
floor, uneven light, noise and a slight camera roll, saved as JPEG.  The
angles a perfect camera would measure (the ground truth of the outline, not
the design angles) are written to ``truth.json`` beside them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from gingercal.imaging.synthetic import PileSpec, render

SEED = 20261217
N_PHOTOS = 4
#: the lumpy outline lies about 1 deg below the flanks the pieces are laid along (seen on these seeds);
#: the design angles are raised by it so that the photos measure about the published 28.6 deg
DESIGN_OFFSET = 0.9


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "photos")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SEED)
    truth = {"note": "synthetic pile photographs made by samples/make_photos.py; not lab photos",
             "seed": SEED, "photos": []}
    for i in range(N_PHOTOS):
        left, right = (float(a) for a in rng.normal(28.6 + DESIGN_OFFSET, 1.2, 2))
        spec = PileSpec(width=1600, height=1200, angle_left_deg=round(left, 2), angle_right_deg=round(right, 2),
                        light_gradient=0.15, vignette=0.1, blur_sigma=0.8, noise_sigma=3.0,
                        roll_deg=float(rng.uniform(-1.0, 1.0)), loose_pieces=int(rng.integers(0, 4)),
                        centre_shift=float(rng.uniform(-0.04, 0.04)), seed=SEED + i)
        image, gt = render(spec)
        name = f"pile_{i + 1:02d}.jpg"
        cv2.imwrite(str(args.out / name), image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        truth["photos"].append({"file": name, "design_left_deg": spec.angle_left_deg,
                                "design_right_deg": spec.angle_right_deg,
                                "truth_left_deg": round(gt.left_deg, 3), "truth_right_deg": round(gt.right_deg, 3),
                                "roll_deg": round(spec.roll_deg, 3), "loose_pieces": spec.loose_pieces})
    (args.out / "truth.json").write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
