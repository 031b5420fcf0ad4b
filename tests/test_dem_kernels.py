"""DEM kernels against slow plain-NumPy references on seeded random configurations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gingercal.dem.kernels import contact_law, rotation, wall_geometry
from gingercal.dem.kernels.stepper import rebuild, rebuild_serial

# -- NumPy oracles --------------------------------------------------------------------------------


def brute_pairs(x, r, clump, skin):
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    cut = r[:, None] + r[None, :] + skin
    i, j = np.nonzero((d < cut) & (clump[:, None] != clump[None, :]))
    return sorted((int(a), int(b)) for a, b in zip(i, j) if a < b)


def closest_on_triangle(p, a, b, c):
    """Slow reference: the best of the face projection (if inside) and the three clamped edge projections."""
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    cands = []
    # barycentric test of the projection
    v0, v1, v2 = b - a, c - a, q - a
    d00, d01, d11, d20, d21 = v0 @ v0, v0 @ v1, v1 @ v1, v2 @ v0, v2 @ v1
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    if v >= 0 and w >= 0 and v + w <= 1:
        cands.append(q)
    for s, e in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - s, e - s) / np.dot(e - s, e - s), 0, 1)
        cands.append(s + t * (e - s))
    return min(cands, key=lambda z: np.linalg.norm(p - z))


def quat_mat(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def axis_rot(k, phi):
    c, s = math.cos(phi), math.sin(phi)
    R = np.eye(3)
    a, b = (k + 1) % 3, (k + 2) % 3
    R[a, a] = c
    R[a, b] = -s
    R[b, a] = s
    R[b, b] = c
    return R


# -- neighbour search -------------------------------------------------------------------------


def _rebuild(x, r, clump, skin, cap=4000, kernel=rebuild_serial, **over):
    m = x.shape[0]
    z = lambda *s: np.zeros(s)  # noqa: E731
    zi = lambda *s: np.zeros(s, dtype=np.int64)  # noqa: E731
    zi32 = lambda *s: np.zeros(s, dtype=np.int32)  # noqa: E731
    info = zi(8)
    row_start = zi(m + 1)
    pair_j = zi32(cap)
    ht = z(cap, 3)
    args = dict(
        sx=x, sr=r, sclump=clump, rmax=float(r.max()), skin=skin, grid=z(7), cell_of=zi(m), cell_start=zi(4 * m + 1),
        cell_list=zi(m), cell_xyz=zi(m, 3), counts=zi(m), row_start=row_start, pair_j=pair_j, ht=ht, hr=z(1, 3), old_start=zi(m + 1),
        old_j=zi32(cap), old_ht=z(cap, 3), old_hr=z(1, 3), tcount=zi(m), tstart=zi(m + 1), tlist=zi32(cap),
        wall_type=zi(0), wall_body=zi(0), wall_geom=z(0, 16), body_rot=z(0, 3, 3), body_pivot0=z(0, 3),
        body_pivot=z(0, 3), build_rot=z(0, 3, 3), build_pivot=z(0, 3), reach=z(0), wcounts=zi(m), wall_start=zi(m + 1),
        wall_k=zi32(1), wht=z(1, 3), whr=z(1, 3), old_wstart=zi(m + 1), old_wk=zi32(1), old_wht=z(1, 3), old_whr=z(1, 3),
        wscratch=zi32(m + 2),
        sx_build=z(m, 3), wplain=zi(0), wsph=zi(0), wsph_x=z(0, 3), wgrid=z(7), wcell_of=zi(0), wcell_start=zi(65),
        wcell_list=zi(0), wcell_xyz=zi(0, 3), cpos=z(1, 3), clump_start=zi(2), cbr=z(0), cid=zi(0), cgrid=z(7),
        ccell_of=zi(0), ccell_start=zi(1), ccell_list=zi(0), ccell_xyz=zi(0, 3), cc_start=zi(1), cc_list=zi32(1),
        sclear=z(m), cclear=z(1), rolling_hist=False, info=info)
    args.update(over)
    status = kernel(**args)
    return status, args


@pytest.mark.parametrize("seed, far", [(0, True), (1, True), (2, True), (3, False), (4, False)])
def test_pair_list_matches_brute_force(seed, far):
    # far: a far cluster makes the grid hashed; without it the grid is dense (its scan tests every sphere of
    # the 9 runs without a branch on the index or the distance: both must still decide as the brute force)
    rng = np.random.default_rng(seed)
    m = 300
    x = rng.uniform(0, 0.1, (m, 3))
    if far:
        x[:20] += 5.0  # a far cluster: the grid must still be bounded
    r = rng.uniform(0.002, 0.006, m)
    clump = np.sort(rng.integers(0, 200, m))
    skin = 0.002
    status, a = _rebuild(x, r, clump, skin)
    assert status == 0
    assert (a["grid"][5] == 0) == far  # nx = 0: hashed
    got = [(i, int(a["pair_j"][p])) for i in range(m) for p in range(a["row_start"][i], a["row_start"][i + 1])]
    assert got == brute_pairs(x, r, clump, skin)
    # transposed index: for each j, the slots (i, j) in increasing i
    for j in range(m):
        slots = a["tlist"][a["tstart"][j]:a["tstart"][j + 1]]
        assert all(a["pair_j"][p] == j for p in slots)
        assert list(slots) == sorted(slots)


def test_spheres_flown_beyond_the_int32_cell_range_are_still_paired():
    # the engine stores cell coordinates in int32, clamped to 2^30 cells: two touching spheres 10^11 m away in x
    # (7 10^12 cells of 14 mm) share their clamped cell with a third twice as far, which the distance test sorts out
    rng = np.random.default_rng(7)
    m = 60
    x = rng.uniform(0, 0.05, (m, 3))
    x[-3:] = [[1.0e11, 0.01, 0.01], [1.0e11 + 0.006, 0.01, 0.01], [2.0e11, 0.01, 0.01]]
    r = np.full(m, 0.004)
    clump = np.arange(m)
    skin = 0.002
    status, a = _rebuild(x, r, clump, skin, cell_xyz=np.zeros((m, 3), dtype=np.int32),
                         cell_of=np.zeros(m, dtype=np.int32), cell_start=np.zeros(4 * m + 1, dtype=np.int32),
                         cell_list=np.zeros(m, dtype=np.int32))
    assert status == 0
    assert a["grid"][5] == 0  # hashed
    assert np.abs(a["cell_xyz"]).max() <= 2 ** 30
    assert a["cell_xyz"][m - 3].tolist() == a["cell_xyz"][m - 1].tolist()  # 10^11 m apart, one clamped cell
    got = [(i, int(a["pair_j"][p])) for i in range(m) for p in range(a["row_start"][i], a["row_start"][i + 1])]
    assert got == brute_pairs(x, r, clump, skin)
    assert (m - 3, m - 2) in got


def test_rebuild_reports_growth_without_touching_arrays():
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 0.02, (100, 3))
    r = np.full(100, 0.003)
    status, a = _rebuild(x, r, np.arange(100), 0.001, cap=10)
    assert status == 1 and a["info"][3] > 10
    assert np.all(a["row_start"] == 0)


def test_histories_survive_a_rebuild():
    rng = np.random.default_rng(3)
    m = 120
    x = rng.uniform(0, 0.05, (m, 3))
    r = np.full(m, 0.004)
    clump = np.arange(m)
    status, a = _rebuild(x, r, clump, 0.002)
    n = a["row_start"][-1]
    keys = {(i, int(a["pair_j"][p])): p for i in range(m) for p in range(a["row_start"][i], a["row_start"][i + 1])}
    hist = {k: rng.normal(size=3) for k in keys}
    for k, p in keys.items():
        a["ht"][p] = hist[k]
    # move a few spheres and rebuild with the same arrays
    x2 = x.copy()
    x2[:10] += 0.003
    a["sx"] = x2
    from gingercal.dem.kernels.stepper import rebuild_serial as rb

    assert rb(**a) == 0
    for i in range(m):
        for p in range(a["row_start"][i], a["row_start"][i + 1]):
            k = (i, int(a["pair_j"][p]))
            expect = hist.get(k, np.zeros(3))
            assert np.array_equal(a["ht"][p], expect)
    assert n > 0


def _lists(a):
    n = int(a["row_start"][-1])
    return {"row_start": a["row_start"].copy(), "pair_j": a["pair_j"][:n].copy(), "ht": a["ht"][:n].copy(),
            "tstart": a["tstart"].copy(), "tlist": a["tlist"][:n].copy()}


def test_parallel_rebuild_matches_the_serial_one_on_both_scan_paths():
    # the parallel build scans once into arenas laid out by the current list, or twice (count, fill)
    # when an arena is too small (the first build: the current list is empty)
    from gingercal.dem.kernels.neighbours import (
        arena_size,
        arenas_fit,
        bin_spheres,
        grid_setup,
        pair_scan_arena,
    )

    rng = np.random.default_rng(11)
    m = 600
    x = rng.uniform(0, 0.08, (m, 3))
    r = rng.uniform(0.003, 0.005, m)
    clump = np.sort(rng.integers(0, 400, m))
    skin = 0.002
    st, s = _rebuild(x, r, clump, skin, cap=20000)
    pt, p = _rebuild(x, r, clump, skin, cap=20000, kernel=rebuild)
    assert st == pt == 0 and s["row_start"][-1] > m
    for k, v in _lists(s).items():
        assert np.array_equal(v, _lists(p)[k]), k
    hist = rng.normal(size=(int(s["row_start"][-1]), 3))
    x2 = x + rng.normal(0, 0.0004, x.shape)
    for a in (s, p):
        a["ht"][: hist.shape[0]] = hist
        a["sx"] = x2.copy()
    # the second build of the parallel kernel takes the one-pass path (checked on copies)
    q = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in p.items()}
    grid_setup(q["sx"], q["rmax"], skin, q["cell_start"].shape[0] - 1, q["grid"])
    bin_spheres(q["sx"], q["grid"], q["cell_of"], q["cell_start"], q["cell_list"], q["cell_xyz"])
    assert arena_size(q["row_start"]) <= q["tlist"].shape[0]
    pair_scan_arena(q["sx"], q["sr"], q["sclump"], skin, q["grid"], q["cell_start"], q["cell_list"], q["cell_xyz"],
                    q["cpos"], q["cbr"], q["clump_start"], q["cc_start"], q["cc_list"], q["counts"], q["row_start"],
                    q["tlist"])
    assert arenas_fit(q["row_start"], q["counts"])
    assert rebuild_serial(**s) == 0 and rebuild(**p) == 0
    got, want = _lists(p), _lists(s)
    for k, v in want.items():
        assert np.array_equal(v, got[k]), k
    got_pairs = [(i, int(p["pair_j"][t])) for i in range(m) for t in range(p["row_start"][i], p["row_start"][i + 1])]
    assert got_pairs == brute_pairs(x2, r, clump, skin)
    assert np.count_nonzero(np.any(p["ht"][: int(p["row_start"][-1])] != 0, axis=1)) > 0  # histories carried


@pytest.mark.parametrize("squeeze", [0.97, 0.3])
def test_parallel_rebuild_reports_growth_without_touching_the_lists(squeeze):
    # 0.97: a few more pairs, the one-pass arenas hold them; 0.3: far more, the two-pass scan counts them
    rng = np.random.default_rng(12)
    x = rng.uniform(0, 0.03, (200, 3))
    r = np.full(200, 0.003)
    status, a = _rebuild(x, r, np.arange(200), 0.001, cap=20000, kernel=rebuild)
    assert status == 0
    before = _lists(a)
    n = int(a["row_start"][-1])
    a["sx"] = x * squeeze
    a["pair_j"], a["old_j"] = a["pair_j"][:n].copy(), a["old_j"][:n].copy()  # no spare slot; tlist keeps its size
    assert rebuild(**a) == 1 and a["info"][3] > n
    if squeeze > 0.9:
        assert a["info"][3] < 1.25 * n
    assert np.array_equal(a["row_start"], before["row_start"])
    assert np.array_equal(a["pair_j"], before["pair_j"])


def _clump_cloud(seed, n=160, box=0.09):
    # clumps of 1-12 spheres (radii 2-5 mm) around random centres: sphere centres x, radii r, clump of each
    # sphere, clump_start, the clump centres and their bounding radii (as Simulation pads them)
    rng = np.random.default_rng(seed)
    size = rng.integers(1, 13, n)
    start = np.concatenate([[0], np.cumsum(size)])
    centre = rng.uniform(0, box, (n, 3))
    off = rng.uniform(-0.008, 0.008, (int(start[-1]), 3))
    off[start[:-1][size == 1]] = 0.0
    r = rng.uniform(0.002, 0.005, int(start[-1]))
    clump = np.repeat(np.arange(n), size)
    x = centre[clump] + off
    cbr = np.maximum.reduceat(np.linalg.norm(off, axis=1) + r, start[:-1]) * (1.0 + 1e-9)
    return x, r, clump, start, centre, cbr


def _broad(args, centre, start, cbr):
    # switch a _rebuild argument set to the clumps' broad phase
    n = centre.shape[0]
    args.update(cpos=centre, clump_start=start, cbr=cbr, cid=np.arange(n), cgrid=np.zeros(7),
                ccell_of=np.zeros(n, dtype=np.int64), ccell_start=np.zeros(8 * n + 1, dtype=np.int64),
                ccell_list=np.zeros(n, dtype=np.int64), ccell_xyz=np.zeros((n, 3), dtype=np.int64),
                cc_start=np.zeros(n + 1, dtype=np.int64), cc_list=np.zeros(20 * n, dtype=np.int32),
                cclear=np.zeros(n))
    return args


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("kernel", [rebuild_serial, rebuild])
def test_the_clumps_broad_phase_finds_the_same_pair_lists(seed, kernel):
    # through the bounding spheres of the clumps: every pair of the spheres' own grid and no other, rows
    # sorted; the first build counts and fills, the second (spheres moved) takes the one-pass arenas
    x, r, clump, start, centre, cbr = _clump_cloud(seed)
    skin = 0.002
    st, grid = _rebuild(x, r, clump, skin, cap=40000, kernel=kernel)
    _, broad = _rebuild(x, r, clump, skin, cap=40000, kernel=rebuild_serial)
    _broad(broad, centre, start, cbr)
    broad["row_start"][:] = 0
    assert kernel(**broad) == 0 and st == 0
    assert int(broad["cc_start"][-1]) > centre.shape[0]  # clump pairs listed
    for k, v in _lists(grid).items():
        assert np.array_equal(v, _lists(broad)[k]), k
    got = [(i, int(broad["pair_j"][p])) for i in range(x.shape[0])
           for p in range(broad["row_start"][i], broad["row_start"][i + 1])]
    assert got == brute_pairs(x, r, clump, skin)
    rng = np.random.default_rng(seed + 7)
    shift = rng.normal(0, 0.0005, centre.shape)  # clumps translate (bounding spheres follow their centres)
    for a in (grid, broad):
        a["sx"] = x + shift[clump]
    broad["cpos"] = centre + shift
    assert kernel(**grid) == 0 and kernel(**broad) == 0
    for k, v in _lists(grid).items():
        assert np.array_equal(v, _lists(broad)[k]), k
    assert _lists(broad)["pair_j"].shape[0] > x.shape[0]


def test_the_broad_phase_reports_clump_pair_growth_without_touching_the_lists():
    x, r, clump, start, centre, cbr = _clump_cloud(3)
    status, a = _rebuild(x, r, clump, 0.002, cap=40000, kernel=rebuild)
    before = _lists(a)
    _broad(a, centre, start, cbr)
    a["cc_list"] = np.zeros(5, dtype=np.int32)
    assert rebuild(**a) == 1 and a["info"][7] > 5 and a["info"][3] == 0
    for k, v in before.items():
        assert np.array_equal(v, _lists(a)[k]), k


def test_wall_clearance_is_the_distance_to_touch_each_unlisted_element():
    # a sphere must move at least |gap| - r against a plane or inside a cylinder to touch it; where the
    # element reports no gap (on the cylinder's axis, outside its mantle) the skin, the rule for what the
    # lists hold
    from gingercal.dem.kernels.neighbours import clump_clearance, wall_scan_once

    skin = 0.001
    r = np.full(4, 0.004)
    g = np.zeros((2, 16))
    g[0, 3:6] = (0, 0, 1)  # floor z = 0
    g[1, 0:3] = (0, 0, 0.1)
    g[1, 3:6] = (0, 0, 1)
    g[1, 6:8] = (0.05, 0.1)  # cylinder R = 0.05 about the z axis, z in [0, 0.2]
    wall_type = np.array([wall_geometry.PLANE, wall_geometry.CYLINDER])
    zi = lambda *s: np.zeros(s, dtype=np.int64)  # noqa: E731

    def scan(x):
        sclear = np.zeros(x.shape[0])
        n = wall_scan_once(x, r, skin, wall_type, zi(2), g, np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 3)),
                           zi(x.shape[0] + 1), np.zeros(8, dtype=np.int32), np.arange(2), zi(0), np.zeros(7), zi(65),
                           zi(0), zi(0, 3), sclear)
        return n, sclear

    # above the floor; near the mantle; touching the floor (listed: no clearance from it); below the
    # floor and the cylinder's open end (the rim circle, 5 cm away)
    x = np.array([[0.01, 0.0, 0.02], [0.04, 0.0, 0.05], [0.01, 0.0, 0.0041], [0.01, 0.0, -0.03]])
    n, sclear = scan(x)
    assert n == 1
    want = [0.02 - 0.004, 0.01 - 0.004, 0.04 - 0.004, 0.03 - 0.004]
    assert sclear == pytest.approx(want, rel=1e-8)
    assert np.all(sclear <= np.array(want))  # never above the true distance (the round-off margin)
    cclear = np.zeros(2)
    clump_clearance(sclear, np.array([0, 3, 4]), cclear)
    assert cclear.tolist() == [sclear[:3].min(), sclear[3]]
    n, sclear = scan(np.array([[0.0, 0.0, 0.05], [0.06, 0.0, 0.05], [0.01, 0.0, 0.05], [0.01, 0.0, 0.0052]]))
    assert sclear.tolist()[:2] == [skin, skin] and sclear[2:] == pytest.approx([0.036, 0.0012])


def test_needs_rebuild_follows_relative_motion_and_wall_clearance():
    from gingercal.dem.kernels.integrate import needs_rebuild

    n = 5
    skin = 0.002
    d = np.array([0.0, 0.0, -0.05])  # all clumps fell 5 cm as one: no pair came closer
    cbox = np.tile(np.concatenate([d, d]), (n, 1))
    cdisp = np.full(n, float(d @ d))
    far = np.full(n, 0.2)
    assert not needs_rebuild(cdisp, cbox, far, 0.0, skin)
    assert needs_rebuild(cdisp, cbox, np.full(n, 0.04), 0.0, skin)  # ... but came within reach of a wall
    assert needs_rebuild(cdisp, cbox, far, 0.16, skin)  # ... or a wall came within theirs
    cbox[2, 2] = cbox[2, 5] = -0.05 + 0.0021  # one clump lagged 2.1 mm behind: pairs may have closed the skin
    assert needs_rebuild(cdisp, cbox, far, 0.0, skin)
    cbox[2, 2] = cbox[2, 5] = -0.05 + 0.0019
    assert not needs_rebuild(cdisp, cbox, far, 0.0, skin)
    small = np.full(n, 0.0009 ** 2)  # twice the largest displacement below the skin, whatever the box
    assert not needs_rebuild(small, np.tile([-1.0, -1, -1, 1, 1, 1], (n, 1)), far, 0.0, skin)


def _local_spans(x, r, skin, d, boxes=None):
    # integrate.local_pair_spans on build positions x (binned as a rebuild bins them) displaced by d: the squared
    # span in units of the skin, or -1
    from gingercal.dem.kernels.integrate import LOCAL_BITS, local_pair_spans
    from gingercal.dem.kernels.neighbours import bin_spheres, grid_setup

    m = x.shape[0]
    grid = np.zeros(7)
    cap = 8000  # a dense grid (the rule's) for the boxes below: 18^3 cells of 14 mm
    grid_setup(x, float(r.max()), skin, cap, grid)
    assert grid[5] > 0
    cell_of = np.zeros(m, dtype=np.int32)
    cell_start = np.zeros(cap + 1, dtype=np.int32)
    cell_list = np.zeros(m, dtype=np.int32)
    cell_xyz = np.zeros((m, 3), dtype=np.int32)
    bin_spheres(x, grid, cell_of, cell_start, cell_list, cell_xyz)
    w = local_pair_spans(x + d, x, cell_xyz, grid, skin, cell_start if boxes is None else boxes,
                         np.zeros(m, dtype=np.int32), math.inf)
    return w if w < 0 else w / float(1 << LOCAL_BITS) ** 2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_local_rebuild_rule_never_lets_an_unlisted_pair_touch(seed):
    # integrate.local_pair_spans on displacement fields that vary across the box: whenever the neighbouring cubes
    # span less than the skin and the global bound stays below the far gap (local_far), no pair the build left out
    # (farther than the skin, surface to surface) touches now, nor moved relative to the other by its gap at the
    # build; and the rule spares rebuilds that the global bound would make
    from gingercal.dem.kernels.integrate import local_far, needs_rebuild

    rng = np.random.default_rng(seed)
    m = 500
    x = rng.uniform(0.0, 0.25, (m, 3))
    r = rng.uniform(0.003, 0.006, m)
    skin = 0.002
    rsum = r[:, None] + r[None, :]
    dist = np.linalg.norm(x[:, None] - x[None], axis=-1)
    unlisted = np.triu(dist >= rsum + skin, 1)
    far = local_far(float(r.max()), skin)
    spared = fired = 0
    for trial in range(120):
        # a shear across the box (far spheres move apart by up to 7 mm, neighbours by far less), slabs moving on
        # their own in half the trials, and a jitter of each sphere
        u, v = rng.normal(size=(2, 3))
        d = rng.uniform(0.0, 0.03) * (x @ u / np.linalg.norm(u))[:, None] * (v / np.linalg.norm(v))
        if trial % 2:
            d += rng.normal(0.0, rng.uniform(0.0, 0.0015), (6, 3))[(x[:, 1] // 0.05).astype(int) % 6]
        d += rng.uniform(0.0, 0.0005) * rng.normal(size=(m, 3))
        span = _local_spans(x, r, skin, d)
        assert span >= 0.0
        diff = np.linalg.norm(d[:, None] - d[None], axis=-1)
        g = min(2.0 * np.linalg.norm(d, axis=1).max(), np.linalg.norm(d.max(0) - d.min(0)))
        if span <= 1.0 and g <= far:
            y = x + d
            now = np.linalg.norm(y[:, None] - y[None], axis=-1)
            assert not np.any(unlisted & (now < rsum)), trial
            assert not np.any(unlisted & (diff > dist - rsum)), trial  # nor could, in any direction
            global_fires = needs_rebuild(np.sum(d * d, 1), np.concatenate([d, d], 1), np.full(m, 1.0), 0.0, skin)
            spared += global_fires
        else:
            fired += 1
    assert spared > 10 and fired > 10, (spared, fired)


def test_the_local_rebuild_rule_measures_cubes_and_gives_up_where_it_cannot_tell():
    rng = np.random.default_rng(7)
    m = 200
    x = rng.uniform(0.0, 0.1, (m, 3))
    r = np.full(m, 0.004)
    skin = 0.002
    d = np.tile([0.003, 0.0, 0.0], (m, 1))  # all moved 3 mm as one: no pair came closer
    assert 0.0 <= _local_spans(x, r, skin, d) < 1e-4  # (the boxes' outward rounding)
    assert _local_spans(x, r, skin, d, boxes=np.zeros(5, dtype=np.int32)) == -1.0  # the cubes do not fit
    lag = d.copy()
    lag[0] = 0.0  # one sphere left 3 mm behind: its cube spans 1.5 skins
    assert _local_spans(x, r, skin, lag) == pytest.approx(1.5 ** 2, rel=1e-5)
    nan = d.copy()
    nan[3, 1] = math.nan
    assert _local_spans(x, r, skin, nan) == -1.0
    huge = d.copy()
    huge[5, 2] = 2.0 ** 31 * skin / 2.0 ** 20  # beyond the boxes' integers
    assert _local_spans(x, r, skin, huge) == -1.0
    # two clusters three cubes (of 2 (2 r + skin) = 20 mm) apart, each moving as a whole: the cubes span nothing;
    # a sphere of one cluster moved 2.2 mm against its neighbours: it does
    two = np.concatenate([rng.uniform(0.0, 0.04, (100, 3)), rng.uniform(0.0, 0.04, (100, 3)) + [0.1, 0.0, 0.0]])
    dd = np.zeros((200, 3))
    dd[:100, 0] = 0.005
    dd[100:, 0] = -0.005
    assert _local_spans(two, np.full(200, 0.004), skin, dd) < 1e-4
    dd[150, 1] = 0.0022
    assert _local_spans(two, np.full(200, 0.004), skin, dd) == pytest.approx(1.1 ** 2, rel=1e-5)


def test_the_decisions_leave_the_pair_bound_to_the_local_rule_below_the_far_gap_only():
    # needs_rebuild_near with ``far``: PAIR_LOCAL + the near list's answer when the pair bound exceeds the skin but not
    # far, and nothing else asks for a rebuild; 2 above far and for a wall within reach; as without far else
    from gingercal.dem.kernels.integrate import PAIR_LOCAL, needs_rebuild_near

    rng = np.random.default_rng(11)
    m = 50
    skin = 0.002
    far = 0.01
    clear = np.full(m, 1.0)
    for trial in range(60):
        d = rng.normal(0.0, rng.uniform(0.0, 0.004), (m, 3))
        nd = d + rng.normal(0.0, rng.uniform(0.0, 0.0005), (m, 3))
        margin = rng.uniform(0.0002, 0.001)
        cbox = np.concatenate([d, d], 1)
        cdisp = np.sum(d * d, 1)
        plain = needs_rebuild_near(cdisp, cbox, clear, 0.0, skin, nd, margin)
        local = needs_rebuild_near(cdisp, cbox, clear, 0.0, skin, nd, margin, far)
        g = min(2.0 * np.sqrt(cdisp.max()), np.linalg.norm(d.max(0) - d.min(0)))
        if plain != 2:
            assert local == plain
        elif g <= far:
            want_near = needs_rebuild_near(cdisp, cbox, clear, 0.0, 1e9, nd, margin)
            assert local == PAIR_LOCAL + want_near
        else:
            assert local == 2
        assert needs_rebuild_near(cdisp, cbox, np.full(m, 0.0), 0.0, skin, nd, margin, far) == 2  # a wall
    d = np.full((m, 3), math.nan)  # NaN: as without far (the run's NaN check stops it)
    args = (np.sum(d * d, 1), np.concatenate([d, d], 1), clear, 0.0, skin, d, 1e-3)
    assert needs_rebuild_near(*args, far) == needs_rebuild_near(*args)


def test_wall_reach_is_the_largest_distance_from_each_pivot():
    from gingercal.dem.kernels.neighbours import wall_reach

    rng = np.random.default_rng(4)
    x = rng.normal(size=(997, 3))
    pivots = rng.normal(size=(3, 3))
    reach = np.zeros(3)
    wall_reach(x, pivots, reach)
    d = x[None] - pivots[:, None]
    want = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]).max(1)
    assert np.array_equal(reach, want)  # the same bits
    x[5] = math.nan  # a sphere at NaN is passed over (the run's NaN check stops the run)
    wall_reach(x, pivots, reach)
    assert np.array_equal(reach, np.sqrt(np.delete(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2, 5, 1)).max(1))


def test_max_speeds_is_the_largest_of_each_component():
    from gingercal.dem.kernels.integrate import max_speeds

    v = np.random.default_rng(2).normal(size=(1001, 3))
    assert max_speeds(v.reshape(-1)) == tuple(np.abs(v).max(0))
    v[17, 1] = math.nan
    assert math.isnan(max_speeds(v.reshape(-1))[1])


@pytest.mark.parametrize("seed", [0, 1])
def test_the_near_list_is_the_listed_pairs_within_the_margin(seed):
    # neighbours.near_count/near_fill (the pairs the spheres' pair kernel computes) against NumPy on a rebuilt list
    from gingercal.dem.kernels.neighbours import near_count, near_fill, near_scatter, near_spread, prefix

    rng = np.random.default_rng(seed)
    m = 400
    x = rng.uniform(0, 0.08, (m, 3))
    r = rng.uniform(0.002, 0.005, m)
    skin, margin = 0.004, 0.0005
    status, a = _rebuild(x, r, np.arange(m), skin, cap=20000)
    assert status == 0
    rs, pj = a["row_start"], a["pair_j"]
    npairs = int(rs[-1])
    pi = np.repeat(np.arange(m), np.diff(rs))
    gap = np.linalg.norm(x[pj[:npairs]] - x[pi], axis=1) - r[pi] - r[pj[:npairs]]
    keep = gap < margin
    assert 50 < keep.sum() < npairs - 50  # both kinds of pair, and some that touch
    assert (gap < 0).sum() > 20
    ht = rng.normal(size=(pj.shape[0], 3))
    ht0 = ht.copy()
    counts = np.zeros(m, dtype=np.int64)
    flags = np.full(pj.shape[0], 5, dtype=np.int32)
    near_count(x, r, rs, pj, margin, counts, flags)
    assert counts.tolist() == np.bincount(pi[keep], minlength=m).tolist()
    assert flags[:npairs].tolist() == keep.astype(int).tolist()
    start = np.zeros(m + 1, dtype=np.int64)
    n = prefix(counts, start)
    cap = pj.shape[0]
    nj, ni, op = (np.full(cap, -1, dtype=np.int32) for _ in range(3))
    nht = np.zeros((cap, 3))
    near_fill(rs, pj, ht, flags, start, nj, ni, op, nht)
    assert n == keep.sum()
    assert op[:n].tolist() == np.flatnonzero(keep).tolist()  # the whole list's order
    assert nj[:n].tolist() == pj[:npairs][keep].tolist() and ni[:n].tolist() == pi[keep].tolist()
    assert np.array_equal(nht[:n], ht0[:npairs][keep])
    # the pairs left out do not touch: their histories end, the others' stay
    assert np.all(ht[:npairs][~keep] == 0.0) and np.array_equal(ht[:npairs][keep], ht0[:npairs][keep])
    # back: histories into their slots, and per-pair rows spread to the whole list's slots, zeros between
    nht[:n] += 1.0
    near_scatter(n, op, nht, ht)
    assert np.array_equal(ht[:npairs][keep], ht0[:npairs][keep] + 1.0)
    f = np.full((cap, 3), 7.0)
    f[:n] = rng.normal(size=(n, 3))
    want = np.zeros((npairs, 3))
    want[keep] = f[:n]
    near_spread(n, npairs, op, f)
    assert np.array_equal(f[:npairs], want)
    g = np.full((cap, 3), 7.0)
    near_spread(0, npairs, op, g)  # an empty near list: all zeros
    assert np.all(g[:npairs] == 0.0)


def test_needs_rebuild_near_decides_the_rebuild_and_the_near_list():
    # integrate.needs_rebuild's decision (2), else whether the spheres may have closed the near list's margin (1)
    from gingercal.dem.kernels.integrate import needs_rebuild, needs_rebuild_near

    rng = np.random.default_rng(3)
    n = 50
    skin, margin = 0.004, 0.0005
    far = np.full(n, 0.2)

    def check(d, near_disp, clear=far, wdisp=0.0):
        # single spheres: each box row is its displacement vector since the build, twice
        cbox = np.concatenate([d, d], axis=1)
        cdisp = np.sum(d * d, axis=1)
        got = needs_rebuild_near(cdisp, cbox, clear, wdisp, skin, near_disp, margin)
        assert (got == 2) == needs_rebuild(cdisp, cbox, clear, wdisp, skin)
        return got

    d = rng.uniform(-0.0008, 0.0008, (n, 3))
    assert check(d, d) == 0  # none moved since the near list
    assert check(4 * d, d) == 2  # pairs may have closed the skin since the build
    assert check(d + [0.0, 0.0, -0.05], d + [0.0, 0.0, -0.05]) == 0  # all fell 5 cm as one: no pair came closer
    fell = np.tile([0.0, 0.0, -0.05], (n, 1))
    assert check(fell, fell - [0.0, 0.0, 0.01]) == 0  # fell as one since the near list too
    assert check(fell, fell, clear=np.full(n, 0.04)) == 2  # ... but came within reach of a wall
    lag = fell.copy()
    lag[7, 0] += 0.98 * margin  # one lags behind: within the bound...
    assert check(lag, fell) == 0
    lag[7, 0] += 0.02 * margin  # ... and at the margin (1 % kept for round-off)
    assert check(lag, fell) == 1
    y = d.copy()
    y[3] += [0.0, 0.0006, 0.0]  # one moved 0.6 mm, the others not: the box's diagonal bounds the approach
    assert check(y, d) == 1
    y[3] = d[3] + [0.0, 0.0004, 0.0]
    assert check(y, d) == 0
    y[5] = d[5] + [0.0, -0.0002, 0.0]  # two moved towards each other: 0.6 mm in all
    assert check(y, d) == 1
    assert needs_rebuild_near(np.sum(y * y, 1), np.concatenate([y, y], 1), far, 0.0, skin, d, math.inf) == 0
    # against NumPy on random displacements, margins, skins and wall clearances (the vectorised pass's keys)
    for seed in range(40):
        g = np.random.default_rng(seed)
        m = int(g.integers(1, 300))
        d = g.normal(size=(m, 3)) * 10.0 ** g.uniform(-5, -2)
        nd = d + g.normal(size=(m, 3)) * 10.0 ** g.uniform(-6, -3)
        clear = g.uniform(0.0005, 0.01, m)
        sk, mg, wd = 10.0 ** g.uniform(-3.5, -2), 10.0 ** g.uniform(-4, -2.5), g.choice([0.0, 0.002])
        cdisp = np.sum(d * d, 1)
        e = d - nd
        want = 2 if needs_rebuild(cdisp, np.concatenate([d, d], 1), clear, wd, sk) else (
            1 if min(4 * np.max(np.sum(e * e, 1)), np.sum(np.ptp(e, axis=0) ** 2)) > (0.99 * mg) ** 2 else 0)
        assert needs_rebuild_near(cdisp, np.concatenate([d, d], 1), clear, wd, sk, nd, mg) == want


def test_the_check_from_blocks_keys_decides_as_the_whole_pass():
    # the fused completion and integrator (stepper.run_steps) writes each block's keys (integrate.near_keys_block);
    # needs_rebuild_keys reduces them: the decision of needs_rebuild_near over all the spheres, for any cut into
    # blocks (empty ones too), and -1 when a block had clumps left to the general integrator
    from gingercal.dem.kernels.integrate import NEAR_KEYS, near_keys_block, needs_rebuild_keys, needs_rebuild_near

    decided = set()
    for seed in range(60):
        g = np.random.default_rng(100 + seed)
        m = int(g.integers(1, 400))
        sk, mg, wd = 10.0 ** g.uniform(-3.5, -2), 10.0 ** g.uniform(-4, -2.5), g.choice([0.0, 0.002])
        d = g.normal(size=(m, 3)) * 10.0 ** g.uniform(-5.5, -2.5)
        nd = d + g.normal(size=(m, 3)) * mg * g.uniform(0.02, 1.0)  # near the margin: lists made or not
        clear = g.uniform(0.0005, 0.01, m)
        cdisp, cbox = np.sum(d * d, 1), np.concatenate([d, d], 1)
        want = needs_rebuild_near(cdisp, cbox, clear, wd, sk, nd, mg)
        cuts = np.sort(np.concatenate([[0, m], g.integers(0, m + 1, 7)]))
        keys = np.full((8, NEAR_KEYS), -7, dtype=np.int64)  # every cell written
        for b in range(8):
            near_keys_block(b, cuts[b], cuts[b + 1], 0, cdisp, cbox.reshape(-1), clear, wd, nd.reshape(-1), keys)
        assert needs_rebuild_keys(keys, sk, mg) == want
        assert needs_rebuild_keys(keys, sk, mg) == want  # the rows reduced into row 0 reduce to it again
        decided.add(int(want))
        near_keys_block(int(g.integers(0, 8)), 0, 0, 2, cdisp, cbox.reshape(-1), clear, wd, nd.reshape(-1), keys)
        assert needs_rebuild_keys(keys, sk, mg) == -1
    assert decided == {0, 1, 2}

# -- wall geometry ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_triangle_closest_point_matches_reference(seed):
    rng = np.random.default_rng(seed)
    for _ in range(200):
        a, b, c = rng.normal(size=(3, 3))
        p = rng.normal(size=3) * 1.5
        g = np.zeros(16)
        g[0:9] = np.concatenate([a, b, c])
        hit, gap, nx, ny, nz, feat = wall_geometry.closest(wall_geometry.TRIANGLE, g, *p, 10.0, 0.0)
        q = closest_on_triangle(p, a, b, c)
        assert gap == pytest.approx(np.linalg.norm(p - q), rel=1e-9, abs=1e-12)
        assert np.allclose(np.array([nx, ny, nz]) * gap, p - q, atol=1e-9)


def test_cylinder_and_rectangle_geometry():
    g = np.zeros(16)
    g[0:3] = [0, 0, 0]
    g[3:6] = [0, 0, 1]
    g[6] = 0.1
    g[7] = 0.2
    hit, gap, nx, ny, nz, f = wall_geometry.closest(wall_geometry.CYLINDER, g, 0.09, 0.0, 0.05, 0.02, 0.0)
    assert hit and gap == pytest.approx(0.01) and (nx, ny, nz) == pytest.approx((-1, 0, 0)) and f == 0
    # beyond the open end, below the rim: distance to the rim circle
    hit, gap, nx, ny, nz, f = wall_geometry.closest(wall_geometry.CYLINDER, g, 0.1, 0.0, -0.21, 0.02, 0.0)
    assert hit and gap == pytest.approx(0.01) and f == 1 and nz == pytest.approx(-1.0)
    r = np.zeros(16)
    r[3:6] = [0, 0, 1]
    r[6:9] = [1, 0, 0]
    r[9:12] = [0, 1, 0]
    r[12:14] = [0.5, 0.25]
    hit, gap, *_ = wall_geometry.closest(wall_geometry.RECTANGLE, r, 0.6, 0.0, 0.01, 0.2, 0.0)
    assert hit and gap == pytest.approx(math.hypot(0.1, 0.01))
    hit, gap, *_ = wall_geometry.closest(wall_geometry.RECTANGLE, r, 0.1, 0.1, -0.05, 0.2, 0.0)
    assert not hit  # behind a one-sided plate


# -- contact law --------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_hertz_mindlin_matches_direct_formula(seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        delta = rng.uniform(1e-6, 1e-4)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        v = rng.normal(size=3) * 0.5
        Rs, ms = rng.uniform(1e-3, 1e-2), rng.uniform(1e-3, 1e-1)
        Es, Gs = rng.uniform(1e6, 1e9), rng.uniform(1e6, 1e9)
        e, mu, dt = rng.uniform(0.1, 1.0), rng.uniform(0, 1), 1e-6
        xi0 = rng.normal(size=3) * 1e-6
        beta = math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi ** 2)
        fx, fy, fz, fne, e_d, e_f, *hist = contact_law.hertz_mindlin(delta, *n, *v, Rs, ms, Es, Gs, beta, mu, False,
                                                                      dt, *xi0)
        # direct formulas of docs/contact-law.md
        vn = v @ n
        Sn = 2 * Es * math.sqrt(Rs * delta)
        Fn = 4 / 3 * Es * math.sqrt(Rs) * delta ** 1.5 - 2 * math.sqrt(5 / 6) * beta * math.sqrt(Sn * ms) * vn
        vt = v - vn * n
        xi = xi0 - (xi0 @ n) * n
        xi *= np.linalg.norm(xi0) / np.linalg.norm(xi)
        xi += vt * dt
        St = 8 * Gs * math.sqrt(Rs * delta)
        eta = -2 * math.sqrt(5 / 6) * beta * math.sqrt(St * ms)
        Ft = -St * xi - eta * vt
        if St * np.linalg.norm(xi) > mu * abs(Fn):
            xi *= mu * abs(Fn) / (St * np.linalg.norm(xi))
            Ft = -St * xi
        expect = -Fn * n + Ft
        assert np.allclose([fx, fy, fz], expect, rtol=1e-10, atol=1e-12 * abs(Fn))
        assert np.allclose(hist, xi, rtol=1e-10, atol=1e-20)
        assert fne == pytest.approx(4 / 3 * Es * math.sqrt(Rs) * delta ** 1.5, rel=1e-12)


def test_rolling_models_direct_formulas():
    hr = (0.0, 0.0, 0.0)
    n = (0.0, 0.0, 1.0)
    wi, wj = (0.0, 3.0, 0.0), (0.0, -1.0, 0.0)
    # cdt: own ω, own lever arm
    t = contact_law.rolling_torque(0, 0.2, 5.0, *n, *wi, *wj, 0.01, 0.02, 0.004, 1e3, 1e-6, 0.3, 1e-5, *hr)
    assert t[:6] == pytest.approx((0, -0.2 * 5 * 0.01, 0, 0, 0.2 * 5 * 0.02, 0))
    # cdt_liggghts: relative ω, reduced radius, opposite torques
    t = contact_law.rolling_torque(1, 0.2, 5.0, *n, *wi, *wj, 0.01, 0.02, 0.004, 1e3, 1e-6, 0.3, 1e-5, *hr)
    assert t[:6] == pytest.approx((0, -0.2 * 5 * 0.004, 0, 0, 0.2 * 5 * 0.004, 0))
    # ... and no twisting torque: ω̂_rel of the whole relative rotation, its normal part removed
    # (LIGGGHTS' rolling_model_cdt.h); ω_rel = (0, 4, 3) here, so the rolling torque is 4/5 of μ_r F R_r
    t = contact_law.rolling_torque(1, 0.2, 5.0, *n, 0.0, 3.0, 2.0, 0.0, -1.0, -1.0, 0.01, 0.02, 0.004, 1e3, 1e-6,
                                   0.3, 1e-5, *hr)
    assert t[:6] == pytest.approx((0, -0.8 * 0.2 * 5 * 0.004, 0, 0, 0.8 * 0.2 * 5 * 0.004, 0), abs=1e-15)
    # epsd: one elastic increment below the cap, with its damping
    kn, Rr, mur, Ir, dt = 1e3, 0.004, 0.2, 1e-6, 1e-7
    t = contact_law.rolling_torque(2, mur, 5.0, *n, *wi, *wj, 0.01, 0.02, Rr, kn, Ir, 0.3, dt, *hr)
    kr = 2.25 * kn * mur ** 2 * Rr ** 2
    mk = -kr * 4.0 * dt
    assert mk > -mur * Rr * 5.0
    assert t[1] == pytest.approx(mk - 0.3 * 2 * math.sqrt(Ir * kr) * 4.0)
    assert t[7] == pytest.approx(mk)


# -- integrator ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_free_rotation_matches_numpy_matrix_splitting(seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    L = rng.normal(size=3)
    inertia = rng.uniform(0.5, 3.0, 3)
    h = 0.01
    out = rotation.free_rotation(*q, *L, *inertia, h)
    qk, Lk = np.array(out[:4]), np.array(out[4:])
    # NumPy: R <- R R_k(phi), L <- R_k(phi)^T L, in the order 3, 2, 1, 2, 3 (axes 2, 1, 0, 1, 2)
    R, Ln = quat_mat(q), L.copy()
    for k, frac in ((2, 0.5), (1, 0.5), (0, 1.0), (1, 0.5), (2, 0.5)):
        phi = frac * h * Ln[k] / inertia[k]
        Rk = axis_rot(k, phi)
        R = R @ Rk
        Ln = Rk.T @ Ln
    assert np.allclose(quat_mat(qk), R, atol=1e-13)
    assert np.allclose(Lk, Ln, atol=1e-13)
    # world angular momentum is invariant
    assert np.allclose(quat_mat(qk) @ Lk, quat_mat(q) @ L, atol=1e-13)


@pytest.mark.parametrize("half_angle", [0.0, 1e-7, 1.4e-3, 0.0099, 0.0101, 0.3, 2.5])
def test_isotropic_rotation_is_the_exact_rotation_on_both_sides_of_the_series(half_angle):
    # below a half angle of 0.01 cos and sin(x)/x come from their Taylor series: the same rotation
    # as cos/sin to round-off; |q| stays within the renormalisation bound over many steps
    rng = np.random.default_rng(5)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    inertia, h = 2.0e-6, 1.0e-4
    w = 2.0 * half_angle / h
    L = w * inertia * axis
    out = rotation.free_rotation(*q, *L, inertia, inertia, inertia, h)
    x = half_angle
    dq = np.array([math.cos(x), *(math.sin(x) * axis)])  # q ⊗ (cos x, sin x ω̂)
    w0, v0 = q[0], q[1:]
    expect = np.array([w0 * dq[0] - v0 @ dq[1:], *(w0 * dq[1:] + dq[0] * v0 + np.cross(v0, dq[1:]))])
    assert np.allclose(out[:4], expect, rtol=0, atol=1e-15)  # a few ulp
    assert np.array_equal(out[4:], L)
    qq = np.array(out[:4])
    for _ in range(2000):
        qq = np.array(rotation.free_rotation(*qq, *L, inertia, inertia, inertia, h)[:4])
    assert abs(qq @ qq - 1.0) <= 1e-14 + 4e-16


def _sphere_states(rng, n, fast):
    # n clumps of one sphere at the centre of mass (csph), isotropic; ``fast`` of them turn by more than
    # 2 SMALL_ANGLE in the step (the general code's cos / sin), the rest by ~1e-3 rad as in a settling pile
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    inertia = np.repeat(rng.uniform(1e-6, 3e-6, n)[:, None], 3, axis=1)
    dt = 1e-4
    omega = rng.normal(size=(n, 3)) * 10.0
    omega[rng.choice(n, fast, replace=False)] *= 1000.0
    omega[3] = 0.0  # one at rest (1/|ω| = 0)
    st = {"cpos": rng.normal(size=(n, 3)), "cquat": q, "cvel": rng.normal(size=(n, 3)), "cL": omega * inertia,
          "cmass": rng.uniform(1e-3, 5e-3, n), "cinertia": inertia, "cforce": rng.normal(size=(n, 3)) * 1e-2,
          "ctorque": rng.normal(size=(n, 3)) * 1e-5, "cw": np.zeros((n, 3)), "cwn": np.zeros(n),
          "csph": np.ones(n, dtype=np.int8), "clump_start": np.arange(n + 1, dtype=np.int64),
          "soffset": np.zeros((n, 3)), "sx": np.zeros((n, 3)), "cdisp": np.zeros(n), "cbox": np.zeros((n, 6))}
    st["ctorque"][3] = 0.0
    st["cL"][3] = 0.0
    st["sx_build"] = st["cpos"] + rng.normal(size=(n, 3)) * 1e-4
    return st, dt


_KDP = ("cpos", "cquat", "cvel", "cL", "cmass", "cinertia", "cforce", "ctorque", "dt", "cw", "cwn", "csph",
        "clump_start", "soffset", "sx", "sx_build", "cdisp", "cbox")


@pytest.mark.parametrize("fast", [0, 7])
def test_the_vectorised_sphere_integrator_is_bit_identical_to_the_general_one(fast):
    from gingercal.dem.kernels import integrate, stepper

    kernels = {"parallel": integrate.kick_drift_place_spheres,
               "serial": stepper.run_steps_serial.py_func.__globals__["kick_drift_place_spheres"]}
    st, dt = _sphere_states(np.random.default_rng(11 + fast), 203, fast)  # not a multiple of the blocks
    assert integrate.all_plain_spheres(st["csph"], st["cinertia"])
    ref = {k: v.copy() for k, v in st.items()}
    integrate.kick_drift_place(*[dt if k == "dt" else ref[k] for k in _KDP])
    for name, kernel in kernels.items():
        got = {k: v.copy() for k, v in st.items()}
        kernel(*[dt if k == "dt" else got[k] for k in _KDP])
        for k in st:
            assert np.array_equal(got[k], ref[k]), (name, k)
    # the fast clumps did go through the general code (their angle is past the series)
    half = 0.5 * dt * np.linalg.norm(st["cL"] / st["cinertia"], axis=1)
    assert (half >= rotation.SMALL_ANGLE).sum() == fast


def test_only_single_isotropic_spheres_take_the_vectorised_integrator():
    from gingercal.dem.kernels import integrate

    st, _ = _sphere_states(np.random.default_rng(2), 10, 0)
    assert integrate.all_plain_spheres(st["csph"], st["cinertia"])
    csph = st["csph"].copy()
    csph[4] = 0  # a clump of several spheres, or a sphere off its clump's centre
    assert not integrate.all_plain_spheres(csph, st["cinertia"])
    inertia = st["cinertia"].copy()
    inertia[6, 2] *= 1.5  # an anisotropic body
    assert not integrate.all_plain_spheres(st["csph"], inertia)


def test_cos_sin_series_gives_cos_and_sin_to_round_off():
    for x in (0.0, 1e-9, -3e-4, 1.4e-3, -0.0099, 0.00999999, 0.01, -0.5, 2.0):
        c, s = rotation.cos_sin(x)
        assert c == pytest.approx(math.cos(x), rel=3e-16, abs=0) and s == pytest.approx(math.sin(x), rel=3e-16, abs=1e-300)


def test_quaternion_rotation_matches_matrix():
    rng = np.random.default_rng(9)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3)
        assert np.allclose(rotation.quat_rotate(*q, *v), quat_mat(q) @ v, atol=1e-14)
        assert np.allclose(rotation.quat_rotate_inv(*q, *v), quat_mat(q).T @ v, atol=1e-14)


def test_row_blocks_cover_every_row_once_with_equal_work():
    from gingercal.dem.kernels.neighbours import ROW_BLOCKS, row_block

    rng = np.random.default_rng(3)
    m = 2000
    counts = rng.poisson(8.0 * (1.0 - np.arange(m) / m))  # a half list: the first rows hold most pairs
    counts[100:140] = 0
    row_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    edges = [row_block(row_start, b, ROW_BLOCKS) for b in range(ROW_BLOCKS + 1)]
    assert edges[0] == 0 and edges[-1] == m and all(a <= b for a, b in zip(edges, edges[1:]))
    work = np.array([row_start[b] - row_start[a] + (b - a) for a, b in zip(edges, edges[1:])])
    per_block = (row_start[-1] + m) / ROW_BLOCKS
    assert np.all(np.abs(work - per_block) <= counts.max() + 1)  # equal up to one row
    first_half = work[:ROW_BLOCKS // 2].sum() / work.sum()
    assert abs(first_half - 0.5) < 0.01  # split by rows instead it would be ~0.75
    assert row_block(np.zeros(1, dtype=np.int64), 0, ROW_BLOCKS) == 0  # no rows


def test_uniform_spheres_needs_one_radius_one_mass_and_a_clump_a_sphere():
    # forces.uniform_spheres decides whether the vectorised pair kernel reads the radius and mass once: only for
    # single spheres (a clump's mass array is shorter than the spheres') of one radius and one mass
    from gingercal.dem.kernels.forces import uniform_spheres

    r, m = np.full(6, 0.01), np.full(6, 0.004)
    assert uniform_spheres(r, m)
    assert not uniform_spheres(r, m[:2])  # clumps of three spheres
    r2, m2 = r.copy(), m.copy()
    r2[4] = 0.0099
    m2[5] = 0.0041
    assert not uniform_spheres(r2, m) and not uniform_spheres(r, m2)
    assert uniform_spheres(r[:1], m[:1]) and uniform_spheres(r[:0], m[:0])
