"""The flanks fitted again over each half of the band: where on its height a pile steepens or flattens."""

import math

import cv2
import numpy as np
import pytest

from gingercal.imaging.batch import ImageResult
from gingercal.imaging.measure import measure_pile
from gingercal.imaging.options import MeasureOptions
from gingercal.imaging.report import image_record


def kinked_pile(lower_deg: float, upper_deg: float, width: int = 1600, height: int = 1200,
                pile_px: float = 300.0) -> np.ndarray:
    """A drawn pile whose flanks rise at ``lower_deg`` up to half its height and at ``upper_deg`` above."""
    img = np.full((height, width, 3), 40, np.uint8)
    floor = int(0.8 * height)
    img[floor:, :] = 80
    hk = 0.5 * pile_px
    du1 = hk / math.tan(math.radians(lower_deg))
    du2 = (pile_px - hk) / math.tan(math.radians(upper_deg))
    cx = width / 2
    pts = [(cx - du1 - du2, floor), (cx - du2, floor - hk), (cx, floor - pile_px), (cx + du2, floor - hk),
           (cx + du1 + du2, floor)]
    cv2.fillPoly(img, [np.round(np.array(pts)).astype(np.int32)], (185, 185, 185), lineType=cv2.LINE_AA)
    return img


def test_a_concave_flank_has_two_angles_a_straight_one_the_same_three_times():
    m = measure_pile(kinked_pile(38.0, 22.0), MeasureOptions())
    # the band's one line lies between the two slopes; each half finds its own
    assert 22.0 + 2.0 < m.mean_deg < 38.0 - 2.0
    for half, want in (("lower", 38.0), ("upper", 22.0)):
        left, right = m.halves[half]
        assert left.angle_deg == pytest.approx(want, abs=0.3) and right.angle_deg == pytest.approx(want, abs=0.3)
        assert m.half_deg(half) == pytest.approx(want, abs=0.3)
    straight = measure_pile(kinked_pile(30.0, 30.0), MeasureOptions())
    assert straight.half_deg("lower") == pytest.approx(straight.mean_deg, abs=0.2)
    assert straight.half_deg("upper") == pytest.approx(straight.mean_deg, abs=0.2)


def test_the_json_record_carries_the_halves_and_their_bands(tmp_path):
    m = measure_pile(kinked_pile(38.0, 22.0), MeasureOptions(band=(0.2, 0.8)))
    rec = image_record(ImageResult(tmp_path / "p.png", "0" * 64, m))
    assert rec["halves"]["lower"]["band"] == [0.2, 0.5] and rec["halves"]["upper"]["band"] == [0.5, 0.8]
    assert rec["halves"]["lower"]["mean_deg"] == pytest.approx(38.0, abs=0.3)
    # a half with too few outline points is null, not a failure of the photo
    thin = measure_pile(kinked_pile(38.0, 22.0), MeasureOptions(band=(0.15, 0.85)))
    object.__setattr__(thin, "halves", {"lower": (None, thin.halves["lower"][1]), "upper": thin.halves["upper"]})
    rec = image_record(ImageResult(tmp_path / "p.png", "0" * 64, thin))
    assert rec["halves"]["lower"]["left_deg"] is None and rec["halves"]["lower"]["mean_deg"] is None
    assert math.isnan(thin.half_deg("lower"))
