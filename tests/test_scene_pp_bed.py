"""Beds of fixed pieces: the half-piece rule, the tiling, placement on a plane, the exact first contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gingercal.dem.state import ClumpTemplate
from gingercal.dem.walls import SphereSet
from gingercal.errors import InputError
from gingercal.io.materials import default_materials
from gingercal.scenes.base import PARTICLE, scene_materials
from gingercal.scenes.bed import (
    BedOptions, PlateFrame, Rect, bed_walls, build_bed, first_contact, half_piece, particle_particle_materials,
    touching,
)


def clump(seed=0, n=30) -> ClumpTemplate:
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(n, 3)) * np.array([0.03, 0.02, 0.006])
    r = rng.uniform(0.004, 0.012, n)
    return ClumpTemplate(c, r, 0.06, np.array([1e-5, 3e-5, 4e-5]))


def test_half_piece_keeps_the_spheres_reaching_across_the_cut_and_lays_the_cut_face_down():
    t = clump()
    up_c, up_r = half_piece(t, "upper")
    lo_c, lo_r = half_piece(t, "lower")
    z, r = t.centres[:, 2], t.radii
    assert up_r.size == int(np.sum(z > -r)) and lo_r.size == int(np.sum(z < r))
    # the spheres crossing the cut belong to both halves; every sphere to at least one
    assert up_r.size + lo_r.size == r.size + int(np.sum(np.abs(z) < r))
    # cut face on the plate: every kept sphere reaches above z = 0; the lower half is turned over (z -> -z)
    assert np.all(up_c[:, 2] + up_r > 0) and np.all(lo_c[:, 2] + lo_r > 0)
    assert np.sort(lo_c[:, 2]) == pytest.approx(np.sort(-z[z < r]))
    # footprint centred on the origin
    for c, rr in ((up_c, up_r), (lo_c, lo_r)):
        lo = (c[:, :2] - rr[:, None]).min(axis=0)
        hi = (c[:, :2] + rr[:, None]).max(axis=0)
        assert lo + hi == pytest.approx([0.0, 0.0], abs=1e-15)


def slab() -> ClumpTemplate:
    # a compact piece: 10 mm spheres 15 mm apart on a 5 x 3 x 2 grid (its footprint has no holes)
    g = np.array(np.meshgrid(np.arange(-2, 3) * 0.015, np.arange(-1, 2) * 0.015, [-0.004, 0.004],
                             indexing="ij")).reshape(3, -1).T
    return ClumpTemplate(g, np.full(g.shape[0], 0.010), 0.06, np.array([1e-5, 3e-5, 4e-5]))


def test_halves_tile_the_plate_and_are_trimmed_at_its_edges():
    t = slab()
    opts = BedOptions()
    bed = build_bed(t, (0.3, 0.15), opts, np.random.default_rng(1))
    assert bed.tiles > 10 and bed.kind == "halves"
    assert np.all(np.abs(bed.centres[:, 0]) <= 0.3) and np.all(np.abs(bed.centres[:, 1]) <= 0.15)
    assert bed.thickness == pytest.approx(float(np.max(bed.centres[:, 2] + bed.radii)))
    # the bed covers the plate: with spacing 0 the halves' bounding rectangles touch, so no point of the
    # plate is farther from a bed sphere's footprint than a rectangle's corner from its nearest disc,
    # 10 mm (sqrt 2 - 1) = 4.1 mm; at the plate's edges, where the spheres whose centres lie off the plate
    # were trimmed, at most the 15 mm sphere spacing less a radius, sqrt 2 (15 - 10) mm = 7.1 mm at a corner
    # (plus the rectangle-corner gap: < 10 mm)
    xs, ys = np.meshgrid(np.linspace(-0.3, 0.3, 121), np.linspace(-0.15, 0.15, 61))
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    d = np.min(np.linalg.norm(pts[:, None, :] - bed.centres[None, :, :2], axis=2) - bed.radii[None, :], axis=1)
    inner = (np.abs(pts[:, 0]) < 0.3 - 0.015) & (np.abs(pts[:, 1]) < 0.15 - 0.015)
    assert np.max(d[inner]) < 0.0042
    assert np.max(d) < 0.010
    # seeded and aligned: the same rng gives the same bed; aligned halves keep their long axis along x
    again = build_bed(t, (0.3, 0.15), opts, np.random.default_rng(1))
    assert np.array_equal(again.centres, bed.centres)
    assert np.unique(np.round(bed.centres[:, 1], 9)).size < 40   # no random yaw: rows of spheres along x
    turned = build_bed(t, (0.3, 0.15), BedOptions(yaw="random"), np.random.default_rng(1))
    assert np.unique(np.round(turned.centres[:, 1], 9)).size > 100


def test_lattice_and_plate_beds():
    lat = build_bed(None, (0.1, 0.05), BedOptions(kind="lattice", sphere_radius=0.006, lattice_pitch=0.02),
                    np.random.default_rng(0))
    assert lat.n_spheres == 60
    assert np.sort(np.unique(lat.centres[:, 0])) == pytest.approx(np.arange(-0.09, 0.091, 0.02))
    assert lat.thickness == 0.006
    flat = build_bed(None, (0.1, 0.05), BedOptions(kind="plate"), np.random.default_rng(0))
    assert flat.n_spheres == 0 and flat.thickness == 0.0
    frame = PlateFrame.of(np.zeros(3), [1.0, 0, -1.0], [1.0, 0, 1.0])
    walls = bed_walls(lat, frame, (0.1, 0.05), plate_material=1)
    assert isinstance(walls[1], SphereSet) and walls[1].material == PARTICLE and walls[0].material == 1
    assert bed_walls(flat, frame, (0.1, 0.05), plate_material=1)[0].material == PARTICLE
    with pytest.raises(InputError, match="kind"):
        BedOptions(kind="gravel")
    with pytest.raises(InputError, match="template"):
        build_bed(None, (0.1, 0.1), BedOptions(), np.random.default_rng(0))


def test_plate_frame_maps_the_bed_onto_an_incline():
    a = math.radians(45)
    f = PlateFrame.of(np.array([0.0, 0, 0.3]), [math.cos(a), 0, -math.sin(a)], [math.sin(a), 0, math.cos(a)])
    assert np.array([f.e1 @ f.e2, f.e1 @ f.normal, f.e2 @ f.normal]) == pytest.approx(np.zeros(3), abs=1e-15)
    assert np.cross(f.e1, f.e2) == pytest.approx(f.normal)
    p = f.to_world(np.array([[0.1, 0.02, 0.01]]))[0]
    assert (p - f.origin) @ f.normal == pytest.approx(0.01)
    assert (p - f.origin) @ f.e1 == pytest.approx(0.1)


def test_first_contact_is_exact_for_a_translation():
    rng = np.random.default_rng(3)
    bed_c = np.column_stack([rng.uniform(-0.05, 0.05, (200, 2)), np.zeros(200)])
    bed_r = rng.uniform(0.002, 0.006, 200)
    x = rng.normal(size=(12, 3)) * 0.01 + np.array([0.0, 0, 0.2])
    r = rng.uniform(0.003, 0.008, 12)
    down = np.array([0.0, 0.2, -1.0]) / math.hypot(0.2, 1.0)
    s, p = first_contact(x, r, bed_c, bed_r, down)
    # at s they just touch (gap 0 within 1e-12 m), a micrometre earlier nothing overlaps
    xs = x + s * down
    gaps = np.linalg.norm(xs[:, None] - bed_c[None], axis=2) - r[:, None] - bed_r[None]
    assert gaps.min() == pytest.approx(0.0, abs=1e-12)
    assert not touching(x + (s - 1e-6) * down, r, bed_c, bed_r)
    assert touching(x + (s + 1e-6) * down, r, bed_c, bed_r)
    # the contact point lies on both surfaces
    i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
    assert np.linalg.norm(p - bed_c[j]) == pytest.approx(bed_r[j])
    assert np.linalg.norm(p - xs[i]) == pytest.approx(r[i])
    # a bare plate: the lowest sphere lands on it, but not beyond its edge
    plate = Rect(PlateFrame.of(np.zeros(3), [1.0, 0, 0], [0, 0, 1.0]), (0.1, 0.1))
    s2, p2 = first_contact(x, r, np.zeros((0, 3)), np.zeros(0), np.array([0.0, 0, -1.0]), plate)
    assert s2 == pytest.approx(float(np.min(x[:, 2] - r)))
    assert p2[2] == pytest.approx(0.0, abs=1e-15)
    far = Rect(PlateFrame.of(np.array([1.0, 0, 0]), [1.0, 0, 0], [0, 0, 1.0]), (0.1, 0.1))
    assert first_contact(x, r, np.zeros((0, 3)), np.zeros(0), np.array([0.0, 0, -1.0]), far)[0] == math.inf


def test_particle_particle_overrides():
    mats = scene_materials(default_materials())
    pp = particle_particle_materials(mats, {"sliding_friction": 0.7})
    assert pp.pair(PARTICLE, PARTICLE).sliding_friction == 0.7
    assert pp.pair(PARTICLE, PARTICLE).restitution == mats.pair(PARTICLE, PARTICLE).restitution
    assert pp.pair(PARTICLE, pp.steel) == mats.pair(PARTICLE, mats.steel)
    with pytest.raises(InputError, match="unknown"):
        particle_particle_materials(mats, {"friction": 0.7})
