"""The repose scene (reduced): a frictional pile has an angle, measured alike both ways; a frictionless one spreads flat."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gingercal.dem.contact_params import MaterialTable, PairSpec, SolidSpec
from gingercal.dem.settings import EngineSettings
from gingercal.dem.state import ClumpTemplate
from gingercal.scenes import repose
from gingercal.scenes.base import pieces_from, repeat_rng, scene_materials
from helpers import REPOSE_CONE

GINGER = SolidSpec("ginger", 1094.7, 2.97e6, 0.46, 1.02e6)
STEEL = SolidSpec("steel", 7850.0, 2.06e11, 0.30, 7.9e10)
R = 0.005


def run(mu, mu_r, out_dir=None, seed=1, **kw):
    table = MaterialTable((GINGER, STEEL), {(0, 0): PairSpec(0.416, mu, mu_r), (0, 1): PairSpec(0.439, mu, mu_r)})
    opts = repose.ReposeOptions(**({"cylinder_diameter": 0.08, "cylinder_height": 0.16, "count": 150, "image_width": 800,
                                    "image_height": 600, "fill_time_max": 1.5} | kw))
    return repose.run_repeat(pieces_from(ClumpTemplate.sphere(R, GINGER.density)), scene_materials(table), opts,
                             EngineSettings(), repeat_rng(seed, 0), out_dir=out_dir)


def _same_view(res) -> float:
    """The positions fit's mean angle over its two flanks of azimuth 0, the rendered view's plane."""
    flanks = [f["angle_deg"] for f in res.info["positions_fit"]["flanks"] if f["azimuth_deg"] == 0.0]
    assert len(flanks) == 2
    return float(np.mean(flanks))


def test_frictional_pile_stands_and_both_measures_agree(tmp_path):
    from PIL import Image

    piles = [run(0.5, 0.3, out_dir=tmp_path if seed == 0 else None, seed=seed, **REPOSE_CONE) for seed in range(4)]
    for res in piles:
        o = res.observables
        assert 20.0 < o["angle_positions_deg"] < 40.0 and 20.0 < o["angle_image_deg"] < 40.0
        assert o["angle_difference_deg"] == pytest.approx(o["angle_image_deg"] - o["angle_positions_deg"])
        assert o["pile_height"] > 3 * 2 * R and math.isfinite(o["time_to_rest"])
        # settled in a cylinder of six diameters: a loose random packing
        assert 0.25 < o["packing_fraction_before_lift"] < 0.62
        assert o["count"] == 300 and res.info["n_spheres"] == 300
        # the photo measure reads the outline of the view the positions fit takes at azimuth 0: on 30 seeds the two
        # differed by -0.9 +- 1.2 deg (mean +- SD; one at -5.2 deg, where the two fits split apex and toe differently)
        assert abs(o["angle_image_deg"] - _same_view(res)) < 6.0
    assert np.mean([r.observables["angle_image_deg"] - _same_view(r) for r in piles]) == pytest.approx(0.0, abs=2.5)
    # the rendered pile, the repose-image overlay of (b) and the profile overlay of (a), per repeat
    for name in ("pile_0000.png", "overlay_0000.png", "profile_0000.png"):
        with Image.open(tmp_path / "images" / name) as im:
            assert im.size == (800, 600), name
            if name != "pile_0000.png":  # drawn in colour on the greyscale render
                rgb = np.asarray(im.convert("RGB")).astype(int)
                assert np.count_nonzero(np.ptp(rgb, axis=2) > 60) > 500, name


def test_a_pile_of_spheres_at_zero_friction_spreads_flat():
    res = run(0.0, 0.0, pile_time_max=1.0)
    # nothing holds a slope: one layer of spheres, no flank to fit, no pile in the picture
    assert res.observables["pile_height"] < 2 * R * 1.2
    assert math.isnan(res.observables["angle_positions_deg"])
    assert any("no flank" in f for f in res.flags)


def test_repose_options_are_checked():
    from gingercal.errors import InputError

    with pytest.raises(InputError, match="band"):
        repose.ReposeOptions(band_low=0.9, band_high=0.5)
    with pytest.raises(InputError, match="count"):
        repose.ReposeOptions(count=-1)
