"""Procedural ginger meshes: closed-mesh invariants, extents, determinism, the size sampler, the CLI, the samples."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull

from gingercal.errors import InputError
from gingercal.shape.ginger_mesh import (
    SPEC_GINGER,
    DimensionDist,
    SizeDistribution,
    ginger_mesh,
    make_population,
    read_distribution,
    sample_dimensions,
    truncnorm_fit,
)

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples" / "meshes"
SAMPLES_EPOCH = "1796083200"   # the SOURCE_DATE_EPOCH named in samples/meshes/README.md


# ----------------------------------------------------------------- independent geometry, written for the tests

def edge_invariants(faces: np.ndarray) -> tuple[bool, bool]:
    """(closed 2-manifold, consistently wound) by counting edges: each undirected edge in exactly two
    faces, and each directed edge exactly once (the two faces traverse it in opposite directions)."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    und = np.sort(directed, axis=1)
    _, counts = np.unique(und, axis=0, return_counts=True)
    _, dcounts = np.unique(directed, axis=0, return_counts=True)
    return bool(np.all(counts == 2)), bool(np.all(dcounts == 1))


def n_bodies(faces: np.ndarray, nverts: int) -> int:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(nverts, nverts))
    return connected_components(g, directed=False)[0]


def solid_moments(v: np.ndarray, f: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, centroid and central second-moment tensor of a closed mesh from signed tetrahedra
    (origin, a, b, c): int x x^T dV = V/20 (aa^T + bb^T + cc^T + ss^T), s = a + b + c (Tonon 2004)."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    s = a + b + c
    V = vol.sum()
    centroid = (vol[:, None] * s / 4.0).sum(axis=0) / V
    second = sum(np.einsum("i,ij,ik->jk", vol, x, x) for x in (a, b, c, s)) / 20.0
    return V, centroid, second - V * np.outer(centroid, centroid)


def extents_along_principal_axes(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    _, c, cov = solid_moments(v, f)
    _, vecs = np.linalg.eigh(cov)
    p = (v - c) @ vecs
    return np.sort(p.max(axis=0) - p.min(axis=0))[::-1]


@pytest.fixture(scope="module")
def pieces():
    dims = [(0.0938, 0.0637, 0.0317), (0.1252, 0.0526, 0.0249), (0.0727, 0.0743, 0.0356)]
    out = []
    for i, (L, W, T) in enumerate(dims):
        L, W, T = sorted((L, W, T), reverse=True)
        out.append(((L, W, T), ginger_mesh(L, W, T, seed=10 + i)))
    return out


def test_closed_one_body_positive_volume(pieces):
    for (L, W, T), m in pieces:
        f = np.asarray(m.faces)
        closed, wound = edge_invariants(f)
        assert closed and wound
        assert n_bodies(f, len(m.vertices)) == 1
        V, _, _ = solid_moments(np.asarray(m.vertices), f)
        assert V > 0                                   # outward winding
        assert 0.1 * L * W * T < V < L * W * T          # a solid of about that size
        assert m.is_watertight and m.is_winding_consistent
        assert len(f) == 3000


def test_extents_match_requested(pieces):
    for want, m in pieces:
        got = extents_along_principal_axes(np.asarray(m.vertices), np.asarray(m.faces))
        np.testing.assert_allclose(got, want, rtol=1e-6)
        # Stored in the principal frame: axis-aligned spans are the extents, x the longest.
        np.testing.assert_allclose(np.ptp(m.vertices, axis=0), want, rtol=1e-6)
        _, c, _ = solid_moments(np.asarray(m.vertices), np.asarray(m.faces))
        assert np.all(np.abs(c) < 1e-9)


def test_knobbly_not_an_ellipsoid(pieces):
    for (L, W, T), m in pieces:
        v, f = np.asarray(m.vertices), np.asarray(m.faces)
        V, _, _ = solid_moments(v, f)
        hull = ConvexHull(v).volume
        ellipsoid = math.pi / 6 * L * W * T
        assert V / hull < 0.9                            # clearly non-convex (knobs, waists)
        assert V / ellipsoid < 0.85                      # a plain ellipsoid of these extents gives 1


def test_deterministic_for_a_seed():
    a = ginger_mesh(0.09, 0.06, 0.03, seed=3)
    b = ginger_mesh(0.09, 0.06, 0.03, seed=3)
    c = ginger_mesh(0.09, 0.06, 0.03, seed=4)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert not np.allclose(a.vertices, c.vertices)


def test_face_count_option():
    m = ginger_mesh(0.09, 0.06, 0.03, seed=1, faces=801)
    assert len(m.faces) == 802                           # rounded up to even
    assert all(edge_invariants(np.asarray(m.faces)))


@pytest.mark.slow
def test_dense_mesh_reaches_100k_faces():
    m = ginger_mesh(0.0938, 0.0637, 0.0317, seed=1, faces=100_000)
    f = np.asarray(m.faces)
    assert len(f) >= 100_000
    assert all(edge_invariants(f)) and n_bodies(f, len(m.vertices)) == 1
    got = extents_along_principal_axes(np.asarray(m.vertices), f)
    np.testing.assert_allclose(got, [0.0938, 0.0637, 0.0317], rtol=1e-6)


# ----------------------------------------------------------------- the size sampler

def _truncnorm_moments(loc, scale, lo, hi):
    # Moments by quadrature of the normal pdf, independent of scipy.stats.truncnorm.
    pdf = lambda x: math.exp(-0.5 * ((x - loc) / scale) ** 2)  # noqa: E731
    z = integrate.quad(pdf, lo, hi)[0]
    m = integrate.quad(lambda x: x * pdf(x), lo, hi)[0] / z
    v = integrate.quad(lambda x: (x - m) ** 2 * pdf(x), lo, hi)[0] / z
    return m, math.sqrt(v)


def test_sampler_bounds_mean_and_sd():
    n = 40_000
    x = sample_dimensions(n, seed=7, include_ends=True)
    assert x.shape == (n, 5)
    for j, name in enumerate(("length", "width", "thickness", "thick_end", "thin_end")):
        d = getattr(SPEC_GINGER, name)
        col = x[:, j]
        assert col.min() >= d.min and col.max() <= d.max
        # Every stated mean is reproduced (4 standard errors).
        assert abs(col.mean() - d.mean) < 4 * col.std() / math.sqrt(n), name
        fit = truncnorm_fit(d)
        m, s = _truncnorm_moments(fit["loc"], fit["scale"], d.min, d.max)
        assert abs(col.std() - s) < 0.02 * s, name
        uniform_sd = (d.max - d.min) / math.sqrt(12)
        if d.sd < uniform_sd:
            assert fit["matched"] and abs(col.std() - d.sd) < 0.02 * d.sd, name
        else:
            # No truncated normal on [min, max] has an SD above the uniform's: the fit says so.
            assert not fit["matched"] and s <= uniform_sd + 1e-9, name
    # The spec's length SD is reachable; its width and thickness SDs are not.
    assert truncnorm_fit(SPEC_GINGER.length)["matched"]
    assert not truncnorm_fit(SPEC_GINGER.thickness)["matched"]


def test_sampler_rows_do_not_depend_on_n():
    a = sample_dimensions(5, seed=2)
    b = sample_dimensions(50, seed=2)
    assert a.shape == (5, 3)
    np.testing.assert_array_equal(a, b[:5])
    assert not np.array_equal(a, sample_dimensions(5, seed=3))


@pytest.mark.parametrize(
    "make, msg",
    [
        (lambda: sample_dimensions(0, 1), "n: expected a number of pieces > 0"),
        (lambda: sample_dimensions(
            3, 1, SizeDistribution("x", DimensionDist(90, -1, 70, 120), *[SPEC_GINGER.width] * 4)), "sd"),
        (lambda: sample_dimensions(
            3, 1, SizeDistribution("x", DimensionDist(90, 10, 130, 120), *[SPEC_GINGER.width] * 4)),
         "expected min < max"),
        (lambda: ginger_mesh(0.09, 0.06, -0.03, seed=1), "thickness"),
        (lambda: ginger_mesh(0.09, 0.06, 0.03, seed=1, faces=10), "faces"),
    ],
)
def test_bad_inputs_are_clear_errors(make, msg):
    with pytest.raises(InputError, match=msg):
        make()


def _write_dist(path: Path, **over) -> Path:
    tables = {"length_mm": (80, 10, 60, 110), "width_mm": (55, 6, 45, 70), "thickness_mm": (45, 5, 35, 55),
              "thick_end_mm": (50, 5, 40, 60), "thin_end_mm": (30, 4, 22, 38)}
    tables.update(over)
    lines = ['format = "gingercal.size_distribution"', "format_version = 1", 'name = "potato"',
             "knobs_min = 0", "knobs_max = 1"]
    for k, (m, s, lo, hi) in tables.items():
        lines += [f"[{k}]", f"mean = {m}", f"sd = {s}", f"min = {lo}", f"max = {hi}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_distribution_file_makes_another_population(tmp_path):
    dist = read_distribution(_write_dist(tmp_path / "potato.toml"))
    assert dist.name == "potato" and dist.knobs_max == 1
    man = make_population(2, 5, tmp_path / "out", faces=600, dist=dist)
    assert [p["file"] for p in man["pieces"]] == ["potato_01.stl", "potato_02.stl"]
    for p in man["pieces"]:
        assert p["knobs"] <= 1 and p["watertight"]
        for d in ("length", "width", "thickness"):
            assert abs(p[f"measured_{d}_mm"] / p[f"sampled_{d}_mm"] - 1) < 1e-3


# ----------------------------------------------------------------- the CLI and the committed samples

def test_cli_writes_files_and_manifest(cli, tmp_path):
    out = tmp_path / "m"
    r = cli("samples", "meshes", "--n", "3", "--seed", "4", "--faces", "500", "--out", out,
            "--json", tmp_path / "m.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "ginger_03.stl" in r.stdout
    man = json.loads((out / "manifest.json").read_text())
    assert man["format"] == "gingercal.sample_meshes" and man["format_version"] == 1
    assert man["provenance"]["command"] == "samples meshes" and man["stl_units"] == "mm"
    assert json.loads((tmp_path / "m.json").read_text())["pieces"] == man["pieces"]
    csv = (out / "manifest.csv").read_text().splitlines()
    assert csv[0].startswith("# format: gingercal.sample_meshes_csv") and len(csv) == 2 + 3
    import trimesh

    for p in man["pieces"]:
        data = (out / p["file"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == p["sha256"]
        assert data[:80].rstrip().endswith(b"units mm")
        m = trimesh.load(out / p["file"])
        got = extents_along_principal_axes(np.asarray(m.vertices, float), np.asarray(m.faces))
        want = [p[f"sampled_{d}_mm"] for d in ("length", "width", "thickness")]
        np.testing.assert_allclose(got, want, rtol=1e-4)     # STL in mm, float32
        assert len(m.faces) == 500


def test_cli_units_m(cli, tmp_path):
    r = cli("samples", "meshes", "--n", "1", "--faces", "400", "--units", "m", "--out", tmp_path)
    assert r.exit_code == 0
    import trimesh

    m = trimesh.load(tmp_path / "ginger_01.stl")
    assert 0.05 < np.ptp(m.vertices, axis=0).max() < 0.13


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--n", "0"], "n: expected a number of pieces > 0"),
        (["--units", "cm"], "units: expected 'mm' or 'm'"),
        (["--faces", "12"], "faces: expected an integer >= 100"),
    ],
)
def test_cli_bad_options(cli, tmp_path, args, msg):
    r = cli("samples", "meshes", "--out", tmp_path, *args)
    assert r.exit_code == 3
    assert msg in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "over, msg",
    [
        ({"width_mm": (55, -6, 45, 70)}, "width_mm.sd: expected a standard deviation > 0"),
        ({"width_mm": (55, 6, 75, 70)}, "width_mm: expected min < max"),
    ],
)
def test_cli_bad_distribution(cli, tmp_path, over, msg):
    r = cli("samples", "meshes", "--out", tmp_path / "o", "--distribution", _write_dist(tmp_path / "d.toml", **over))
    assert r.exit_code == 3 and msg in r.stderr


def test_cli_distribution_unknown_key(cli, tmp_path):
    p = _write_dist(tmp_path / "d.toml")
    p.write_text(p.read_text().replace("knobs_min = 0", "knobs_min = 0\ncolour = 1"))
    r = cli("samples", "meshes", "--out", tmp_path / "o", "--distribution", p)
    assert r.exit_code == 4 and "unknown key(s) colour" in r.stderr


#: How far a regenerated sample may be from the committed one on another machine (see the test below).
VERTEX_ATOL_MM = 5e-3
NUMBER_RTOL = 1e-4


def test_committed_samples_regenerate_byte_identically(tmp_path, monkeypatch):
    man = json.loads((SAMPLES / "manifest.json").read_text())
    assert len(man["pieces"]) >= 8 and man["synthetic"] is True
    total = sum(f.stat().st_size for f in SAMPLES.iterdir())
    assert total < 5e6
    monkeypatch.setenv("SOURCE_DATE_EPOCH", SAMPLES_EPOCH)
    make_population(man["n"], man["seed"], tmp_path, faces=man["faces_requested"], units=man["stl_units"])
    # Same topology and the same vertices to VERTEX_ATOL_MM; numbers to NUMBER_RTOL relative. Not byte for byte:
    # a numpy/scipy update (2026-12) moved float32 vertices by one unit in the last place (3.8e-6 mm) and the
    # last digits of fitted distribution parameters, and with them the STL hashes; another CPU (AVX-512 against
    # the AVX2 machine that wrote the samples, 2026-12-24) moved the thick-end fit's loc by 35 % along the flat
    # ridge of its likelihood (its mean by 1.2e-6, its sd by 1e-4 relative), the sampled thick ends by up to
    # 1.1e-5 relative and the vertices by up to 1.1e-3 mm (1e-5 of a piece). Byte identity holds within one
    # environment.
    for p in man["pieces"]:
        a, b = _stl(tmp_path / p["file"]), _stl(SAMPLES / p["file"])
        assert a.shape == b.shape and np.allclose(a, b, rtol=0, atol=VERTEX_ATOL_MM), p["file"]
    _same_table(tmp_path / "manifest.csv", SAMPLES / "manifest.csv")
    fresh = json.loads((tmp_path / "manifest.json").read_text())
    assert len(fresh["pieces"]) == len(man["pieces"])
    for f, m in zip(fresh["pieces"], man["pieces"]):
        assert set(f) == set(m)
        for k in f:
            if k != "sha256":
                _same_value(f[k], m[k], k)


def _stl(path) -> np.ndarray:
    """Triangle vertex coordinates (n, 3, 3) of a binary STL, float64."""
    data = path.read_bytes()
    n = int(np.frombuffer(data[80:84], dtype="<u4")[0])
    rec = np.frombuffer(data[84:84 + 50 * n], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    return rec["v"].astype(np.float64)


def _same_value(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for k in a:
            _same_value(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for x, y in zip(a, b):
            _same_value(x, y, where)
    elif isinstance(a, float) or isinstance(b, float):
        assert math.isclose(a, b, rel_tol=NUMBER_RTOL, abs_tol=1e-9), (where, a, b)
    else:
        assert a == b, (where, a, b)


def _same_table(pa, pb) -> None:
    la, lb = pa.read_text().splitlines(), pb.read_text().splitlines()
    assert len(la) == len(lb) and la[:2] == lb[:2]
    header = la[1].split(",")
    for ra, rb in zip(la[2:], lb[2:]):
        for h, x, y in zip(header, ra.split(","), rb.split(",")):
            if h == "sha256":
                continue
            try:
                assert math.isclose(float(x), float(y), rel_tol=NUMBER_RTOL), (h, x, y)
            except ValueError:
                assert x == y, (h, x, y)
