"""`gingercal pipeline` through the simulating steps: cached reruns, a kill mid-step, the report in a browser.

The lab here is small on purpose (a 12 mm pebble filled with 4 spheres, two particle-steel tests with 2
simulated repeats, two photos): it exercises the cache, the resume and the report of the simulating steps
in seconds. The whole chain at the samples' scale is the README's main job (samples/lab.toml), whose
report the browser test renders when it is there (GINGERCAL_MAIN_JOB_OUT, set by .ci/run).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gingercal.pipeline import run_pipeline

LAB = """format = "gingercal.pipeline"
format_version = 1
title = "pipeline chain test"
seed = 3

[fill]
mesh = "pebble.stl"
max_spheres = 4
min_radius_mm = 2.0

[bench.restitution]
csv = "bench/restitution.csv"

[bench.rolling]
csv = "bench/rolling.csv"

[check]
tests = ["restitution", "rolling"]
inverse = ["restitution"]
repeats = 2
max_trials = 4

[repose_image]
photos = ["photos/pile_01.jpg", "photos/pile_02.jpg"]
"""


def _strip(obj):
    """A JSON document without what differs between two identical runs: times, paths, durations."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items()
                if k not in ("created", "finished", "seconds", "wall_s", "provenance", "path", "time_s",
                             "timings", "elapsed_s")}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    import trimesh

    from conftest import SAMPLES

    d = tmp_path_factory.mktemp("lab")
    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    m.apply_scale([6.0, 4.5, 4.0])
    m.export(d / "pebble.stl")
    (d / "bench").mkdir()
    for f in ("restitution.csv", "rolling.csv"):
        shutil.copy(SAMPLES / "bench" / f, d / "bench" / f)
    (d / "photos").mkdir()
    for f in ("pile_01.jpg", "pile_02.jpg"):
        shutil.copy(SAMPLES / "photos" / f, d / "photos" / f)
    (d / "lab.toml").write_text(LAB)
    return d


@pytest.fixture(scope="module")
def first(lab, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    return run_pipeline(lab / "lab.toml", out), out


def test_chain_runs_every_step_and_records_it(first):
    r, out = first
    assert r.ran == ["fill", "bench.restitution", "bench.rolling", "materials", "check", "repose-image",
                     "final-materials", "report"]
    check = json.loads((out / "check" / "step.json").read_text())
    assert check["format"] == "gingercal.pipeline-step" and set(check["made_from"]["inputs"]) == {
        "materials", "clump", "csv_restitution", "csv_rolling"}
    res = check["result"]
    assert set(res["checks"]) == {"restitution", "rolling"} and "restitution" in res["inverse"]
    # the inverse value is what the final materials carry for the particle-steel restitution
    from gingercal.io.materials import read_materials

    m = read_materials(out / "materials.toml")
    inv = res["inverse"]["restitution"]
    if "failed" not in inv:
        assert m.contact("particle-steel").restitution.value == pytest.approx(inv["value"])
    photos = r.records["repose-image"].result
    assert photos["n_ok"] == 2 and 20 < photos["pooled"]["mean_deg"] < 40
    md = (out / "report.md").read_text()
    for section in ("Materials", "Simulated bench tests", "Clump", "Pile photographs", "Reproduce"):
        assert f"## {section}" in md
    # every figure the markdown links exists
    import re

    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(links) == 3 and all((out / p).is_file() for p in links)


def test_rerun_does_no_work(first, lab):
    r0, out = first
    r = run_pipeline(lab / "lab.toml", out)
    assert r.ran == ["report"]
    assert {k: v.key for k, v in r.records.items()} == {k: v.key for k, v in r0.records.items()}


def test_editing_one_bench_csv_reruns_only_downstream(lab, tmp_path):
    shutil.copytree(lab, tmp_path / "lab")
    out = tmp_path / "out"
    run_pipeline(tmp_path / "lab" / "lab.toml", out)
    csv = tmp_path / "lab" / "bench" / "rolling.csv"
    text = csv.read_text().splitlines()
    text[-1] = ",".join(text[-1].split(",")[:-1] + [str(float(text[-1].split(",")[-1]) + 5)])
    csv.write_text("\n".join(text) + "\n")
    r = run_pipeline(tmp_path / "lab" / "lab.toml", out)
    # fill, the restitution bench step and the photos are not downstream of rolling.csv
    assert r.ran == ["bench.rolling", "materials", "check", "final-materials", "report"]
    assert {s.name for s in r.steps if s.status == "cached"} == {"fill", "bench.restitution", "repose-image"}


def _run_cli(lab: Path, out: Path) -> subprocess.Popen:
    env = dict(os.environ, COLUMNS="120")
    return subprocess.Popen([sys.executable, "-m", "gingercal", "pipeline", str(lab / "lab.toml"), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)


def test_killed_mid_step_resumes_with_identical_results(first, lab, tmp_path):
    _, ref = first
    out = tmp_path / "out"
    p = _run_cli(lab, out)
    # kill once the check step has finished at least one simulated repeat of its own
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        if p.poll() is not None:
            break
        if (out / "check" / ".key").is_file() and list((out / "check").rglob("repeat_*")):
            break
        time.sleep(0.05)
    assert p.poll() is None, "the run ended before the check step was reached: the test cannot kill it mid-step"
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert not (out / "check" / "step.json").exists() and (out / "fill" / "step.json").exists()
    r = run_pipeline(lab / "lab.toml", out)
    assert "check" in r.ran and "fill" not in r.ran
    for rel in ("check/step.json", "fill/step.json", "repose-image/step.json"):
        a, b = json.loads((ref / rel).read_text()), json.loads((out / rel).read_text())
        # (keys may differ: the materials files carry the time their values were set)
        assert _strip(a["result"]) == _strip(b["result"]), rel
    from gingercal.io.materials import read_materials

    ma, mb = read_materials(ref / "materials.toml"), read_materials(out / "materials.toml")
    assert ma.contact("particle-steel").restitution.value == mb.contact("particle-steel").restitution.value


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def _render(html: Path, tmp_path: Path) -> tuple[str, Path]:
    exe = _chromium()
    if exe is None:
        if os.environ.get("GINGERCAL_REQUIRE_CHROMIUM"):
            pytest.fail("GINGERCAL_REQUIRE_CHROMIUM is set but no chromium is installed (.ci/run installs Debian's)")
        pytest.skip("no chromium on this machine (.ci/run installs Debian's chromium)")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'chrome-profile'}", "--virtual-time-budget=10000"]
    url = html.resolve().as_uri()
    dom = subprocess.run([exe, *flags, "--dump-dom", url], capture_output=True, text=True, timeout=120).stdout
    shot = tmp_path / "report.png"
    subprocess.run([exe, *flags, "--window-size=1200,2400", f"--screenshot={shot}", url], capture_output=True,
                   timeout=120)
    return dom, shot


def _figures_loaded(dom: str) -> tuple[int, int]:
    import re

    m = re.search(r'<body[^>]*data-figures="(\d+)/(\d+)"', dom)
    assert m, "the page's figure counter did not run (no data-figures on <body>)"
    return int(m.group(1)), int(m.group(2))


def test_report_renders_in_chromium_with_every_figure(first, tmp_path):
    _, out = first
    dom, shot = _render(out / "report.html", tmp_path)
    ok, n = _figures_loaded(dom)
    assert n == 3 and ok == n
    assert shot.is_file() and shot.stat().st_size > 10_000


def test_main_job_report_renders_in_chromium(tmp_path):
    """The README's main job (samples/lab.toml) report: every figure loads (CI sets GINGERCAL_MAIN_JOB_OUT)."""
    where = os.environ.get("GINGERCAL_MAIN_JOB_OUT")
    if not where:
        pytest.skip("GINGERCAL_MAIN_JOB_OUT not set (.ci/run sets it after running the README's main job)")
    html = Path(where) / "report.html"
    assert html.is_file(), f"{html}: the main job wrote no report"
    dom, shot = _render(html, tmp_path)
    ok, n = _figures_loaded(dom)
    assert n >= 8 and ok == n, f"{ok} of {n} figures loaded"
    for section in ("Materials", "Steepest ascent", "Box–Behnken design", "Response surface", "Validation",
                    "Sim-to-real gap"):
        assert section in dom


SEARCH = """
[scene]
cylinder_diameter = 0.07
cylinder_height = 0.12
count = 100
image_width = 480
image_height = 360
fill_time_max = 1.0
pile_time_max = 1.5

[search]
factors = { e1 = [0.3, 0.6], f3 = [0.4, 0.8], f4 = [0.2, 0.6] }
budget = 10
tol = 3.0
replicates = 2
"""


@pytest.mark.slow
def test_gp_search_step_feeds_the_final_materials(lab, tmp_path):
    shutil.copytree(lab, tmp_path / "lab")
    (tmp_path / "lab" / "lab.toml").write_text(LAB + SEARCH)
    out = tmp_path / "out"
    r = run_pipeline(tmp_path / "lab" / "lab.toml", out)
    assert "search" in r.ran
    res = r.records["search"].result
    assert res["simulations"] <= 10 and res["status"] in ("converged", "budget", "unreachable")
    from gingercal.io.materials import read_materials

    pp = read_materials(out / "materials.toml").contact("particle-particle")
    if res["recommended"]:
        assert pp.restitution.value == pytest.approx(res["recommended"]["factors"]["e1"])
        assert pp.restitution.command == "pipeline search"
    assert "## GP sequential design" in (out / "report.md").read_text()
