"""`gingercal optimise run`: a small design on a reduced repose scene; responses filled, reruns idle, retries."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from gingercal.doe.scene_task import SceneTask, optimise_run
from gingercal.errors import InputError
from gingercal.io.atomic import read_json
from gingercal.io.design_csv import read_design_csv
from gingercal.io.materials import read_materials
from helpers import REPOSE_CONE, scene_sets, sphere_clump



# the cone of tests/helpers.py (both angle measures on any seed; ~2 s a run here), rendered at 480 x 360
OPTS = REPOSE_CONE | {"image_width": 480, "image_height": 360, "fill_time_max": 1.5}
SETS = scene_sets(OPTS)
TARGETS = (("e1", "contacts.particle-particle", "restitution"), ("f3", "contacts.particle-particle", "sliding_friction"))


@pytest.fixture
def setup(tmp_path, cli):
    mats = tmp_path / "materials.toml"
    assert cli("materials", "init", mats).exit_code == 0
    clump = sphere_clump(tmp_path / "small.clump.json", R=0.005)
    design = tmp_path / "design.csv"
    r = cli("optimise", "design", "factorial-2", "--factor", "e1=0.3:0.5", "--factor", "f3=0.4:0.7",
            "--response", "theta_deg", "--no-randomise", "--out", design)
    assert r.exit_code == 0, r.stdout + r.stderr
    return design, mats, clump


def _run(cli, design, mats, clump, out, *extra):
    return cli("optimise", "run", design, "--scene", "repose", "--clump", clump, "--materials", mats, "--out", out,
               "--workers", "0", *SETS, *extra)


def test_every_row_is_simulated_with_its_values_and_a_rerun_does_no_work(tmp_path, cli, setup):
    design, mats, clump = setup
    out = tmp_path / "batch"
    r = _run(cli, design, mats, clump, out, "--json", tmp_path / "s.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "4 run(s) finished" in r.stdout
    assert "[green]" not in r.stdout and "finished" in r.stdout.split("Runs (")[1]  # regression: literal markup
    d, _ = read_design_csv(design)
    _, t = read_design_csv(out / "design.csv")
    theta = dict(zip(t.column("run_id"), t.numeric("theta_deg")))
    assert len(theta) == 4 and all(math.isfinite(v) for v in theta.values())
    assert read_design_csv(design)[1].column("theta_deg") == [""] * 4  # the input design is untouched
    for i, row in enumerate(d.actual):
        run = out / "runs" / f"r{i + 1:03d}"
        # the run's materials copy holds the row's values in the default targets, read back independently
        doc = tomllib.loads((run / "materials.toml").read_text())
        pp = doc["contacts"]["particle-particle"]
        assert pp["restitution"]["value"] == pytest.approx(row[0], rel=1e-15)
        assert pp["sliding_friction"]["value"] == pytest.approx(row[1], rel=1e-15)
        assert pp["rolling_friction"]["value"] == 0.450  # not a factor: the base value
        sim = read_json(run / "simulation" / "result.json", expected_format="gingercal.simulation")
        assert sim["seed"] == 1000 + i + 1
        # the cell is the pooled (both flanks) angle of the rendered pile
        o = sim["repeats"][0]["observables"]
        assert theta[f"r{i + 1:03d}"] == pytest.approx(o["angle_image_deg"], rel=1e-12)
        assert o["angle_image_deg"] == pytest.approx(0.5 * (o["angle_image_left_deg"] + o["angle_image_right_deg"]),
                                                     abs=1e-9)
    assert read_json(tmp_path / "s.json", expected_format="gingercal.optimise_run")["finished"]

    mtimes = {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("result.json")}
    r = _run(cli, design, mats, clump, out)
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "0 run(s) finished, 4 already done" in r.stdout
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("result.json")} == mtimes
    assert dict(zip(*(read_design_csv(out / "design.csv")[1].column(c) for c in ("run_id", "theta_deg")))) == \
        {k: repr(float(v)) for k, v in theta.items()}

    # a run killed before its result was written (fill checkpointed, repeat missing) is the only one run again
    (out / "runs" / "r002" / "result.json").unlink()
    (out / "runs" / "r002" / "simulation" / "repeats" / "repeat_0000.json").unlink()
    r = _run(cli, design, mats, clump, out, "--flank", "left", "--in-place")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "1 run(s) finished, 3 already done" in r.stdout
    # --in-place fills the design itself; --flank left reads the left flank (from the stored results)
    _, t2 = read_design_csv(design)
    for rid, v in zip(t2.column("run_id"), t2.numeric("theta_deg")):
        sim = read_json(out / "runs" / rid / "simulation" / "result.json")
        assert v == pytest.approx(sim["repeats"][0]["observables"]["angle_image_left_deg"], rel=1e-12)
    sim = read_json(out / "runs" / "r002" / "simulation" / "result.json")
    assert "resumed from the checkpoint after the fill" in sim["repeats"][0]["flags"]

    # other scene options in the same folder: refused, not mixed with the finished runs
    r = _run(cli, design, mats, clump, out, "--set", "lift_speed=0.5")
    assert r.exit_code == 7 and "other options" in r.stderr


class FlakyTask(SceneTask):
    """Fails the first ``fail`` attempts of every run (counted in the runner's attempts log)."""

    fail = 1

    def __call__(self, spec, folder):
        if sum(1 for _ in open(Path(folder) / "attempts.log")) <= self.fail:
            raise RuntimeError("worker crashed")
        return super().__call__(spec, folder)


def test_a_failed_run_is_retried_and_a_run_that_keeps_failing_is_reported(tmp_path, setup):
    design, mats, clump = setup
    task = FlakyTask("repose", str(mats), str(clump), None, TARGETS, "angle_image_deg", 1, None,
                     tuple(sorted(OPTS.items())))
    r = optimise_run(design, tmp_path / "b", mats, clump=clump, workers=0, options=OPTS, task=task, retries=1)
    assert r.report.ok and r.report.retried == {f"r00{i}": 2 for i in range(1, 5)}
    assert len(r.responses) == 4
    assert read_json(tmp_path / "b" / "runs" / "r003" / "result.json")["attempts"] == 2

    class Broken(FlakyTask):
        fail = 99

    task = Broken(*[getattr(task, f) for f in ("scene", "materials", "clump", "population", "targets", "response",
                                                 "repeats", "scene_file", "options")])
    r = optimise_run(design, tmp_path / "c", mats, clump=clump, workers=0, task=task, retries=2)
    assert set(r.report.failed) == {"r001", "r002", "r003", "r004"}
    assert "worker crashed" in r.report.failed["r001"]
    assert r.responses == {} and set(r.missing) == {"r001", "r002", "r003", "r004"}
    assert sum(1 for _ in open(tmp_path / "c" / "runs" / "r001" / "attempts.log")) == 3
    assert read_json(tmp_path / "c" / "runs" / "r001" / "error.json")["error"].startswith("RuntimeError")


def test_bad_maps_and_values_are_clear_errors(tmp_path, cli, setup):
    design, mats, clump = setup
    r = _run(cli, design, mats, clump, tmp_path / "o", "--map", "e1=particle-particle.stiffness")
    assert r.exit_code == 3 and "contact properties are" in r.stderr
    r = _run(cli, design, mats, clump, tmp_path / "o", "--map", "zz=particle.density")
    assert r.exit_code == 3 and "zz" in r.stderr
    r = _run(cli, design, mats, clump, tmp_path / "o", "--map", "e1=particle-wood.restitution")
    assert r.exit_code == 3 and "particle-wood" in r.stderr
    other = tmp_path / "other.csv"
    assert cli("optimise", "design", "factorial-2", "--factor", "mu=0.3:0.5", "--factor", "f3=1.2:1.4",
               "--out", other).exit_code == 0
    r = _run(cli, other, mats, clump, tmp_path / "o")
    assert r.exit_code == 3 and "'mu' has no materials target" in r.stderr
    r = _run(cli, other, mats, clump, tmp_path / "o", "--map", "mu=particle-particle.restitution", "--map",
             "f3=particle-particle.restitution")
    assert r.exit_code == 3 and "restitution must be in (0, 1]" in r.stderr
    r = _run(cli, design, mats, clump, tmp_path / "o", "--flank", "top")
    assert r.exit_code == 3 and "--flank" in r.stderr
    assert not (tmp_path / "o" / "runs").exists()  # nothing ran
    # a scene option the scene refuses fails inside every run: reported per run, exit code 7 (BatchError)
    r = _run(cli, design, mats, clump, tmp_path / "f", "--set", "steps_per_contact=0", "--retries", "0")
    assert r.exit_code == 7 and "4 run(s) failed" in r.stderr and "steps_per_contact" in r.stdout
    assert read_materials(mats).contacts["particle-particle"].restitution.value == 0.416  # the base file untouched



class KnownTask(SceneTask):
    """No simulation: a response known in closed form, with a flat pile (no angle) and a run that always fails."""

    def __call__(self, spec, folder):
        if spec.folder_name == "r003":
            raise RuntimeError("scene crashed")
        e1, f3 = spec.params["e1"], spec.params["f3"]
        angle = None if spec.folder_name == "r002_rep2" else 10 * e1 + f3 + 0.1 * spec.replicate
        return {"response": angle, "observables": {"angle_image_deg": angle, "angle_image_left_deg": 1.0,
                                                    "angle_image_right_deg": 2.0}, "flags": {"flat": 1}}


def test_replicates_are_averaged_and_incomplete_rows_stay_empty(tmp_path, setup):
    design, mats, clump = setup
    d, _ = read_design_csv(design)
    task = KnownTask("repose", str(mats), str(clump), None, TARGETS, "angle_image_deg")
    r = optimise_run(design, tmp_path / "b", mats, clump=clump, workers=0, task=task, replicates=3, retries=0)
    assert set(r.report.failed) == {"r003"}
    row = {f"r{i + 1:03d}": (e1, f3) for i, (e1, f3) in enumerate(d.actual)}
    e1, f3 = row["r001"]
    assert r.responses["r001"]["mean"] == pytest.approx(10 * e1 + f3 + 0.2, rel=1e-12)
    assert r.responses["r001"]["sd"] == pytest.approx(0.1, rel=1e-9) and r.responses["r001"]["n"] == 3
    e1, f3 = row["r002"]  # replicate 2 had no angle: the mean of 1 and 3, with a note
    assert r.responses["r002"]["mean"] == pytest.approx(10 * e1 + f3 + 0.2, rel=1e-12)
    assert r.responses["r002"]["n"] == 2 and "r002_rep2" in r.notes["r002"]
    assert "r003" not in r.responses and "scene crashed" in r.missing["r003"]  # one replicate failed: empty cell
    _, t = read_design_csv(tmp_path / "b" / "design.csv")
    cells = dict(zip(t.column("run_id"), t.column("theta_deg")))
    assert cells["r003"] == "" and float(cells["r004"]) == pytest.approx(10 * row["r004"][0] + row["r004"][1] + 0.2)
    with pytest.raises(InputError, match="--in-place"):
        optimise_run(design, design.parent, mats, clump=clump, workers=0, task=task)
    assert not (design.parent / "runs").exists()


@pytest.mark.slow
def test_dask_local_cluster_survives_a_killed_worker_and_a_killed_batch(tmp_path, setup):
    """Two Dask workers; one killed mid-batch; then the whole batch killed and rerun: nothing finished is lost."""
    design, mats, clump = setup
    cmd = [sys.executable, "-m", "gingercal", "optimise", "run", str(design), "--clump", str(clump), "--materials",
           str(mats), "--out", str(tmp_path / "b"), "--cluster", "local:2", *SETS]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    runs = tmp_path / "b" / "runs"
    deadline = time.time() + 120
    while time.time() < deadline and not list(runs.glob("*/result.json")):
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)  # the batch and its workers die after the first result
    p.wait()
    done = {q.parent.name: q.stat().st_mtime_ns for q in runs.glob("*/result.json")}
    assert done
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"{len(done)} already done" in r.stdout
    assert {k: (runs / k / "result.json").stat().st_mtime_ns for k in done} == done
    _, t = read_design_csv(tmp_path / "b" / "design.csv")
    assert all(math.isfinite(v) for v in t.numeric("theta_deg"))


@pytest.mark.slow
def test_dask_worker_killed_mid_batch_loses_nothing_and_the_batch_completes(tmp_path, setup):
    import threading

    from distributed import Client, LocalCluster

    design, mats, clump = setup
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        pids = list(client.run(os.getpid).values())
        box = {}
        th = threading.Thread(target=lambda: box.setdefault("r", optimise_run(
            design, tmp_path / "b", mats, clump=clump, options=OPTS, scheduler=cl.scheduler_address)))
        th.start()
        runs = tmp_path / "b" / "runs"
        deadline = time.time() + 120
        while time.time() < deadline and not list(runs.glob("*/result.json")):
            time.sleep(0.1)
        # the simulated repeats finished so far (a result a dead worker held is asked for again by Dask,
        # but the scene then reads its finished repeat back instead of simulating it again)
        done = {q: (q.stat().st_mtime_ns, q.read_bytes()) for q in runs.glob("*/simulation/repeats/*.json")}
        os.kill(pids[0], signal.SIGKILL)  # a worker dies with the batch half done
        th.join(300)
    r = box["r"]
    assert r.report.ok and len(r.responses) == 4
    assert done and {q: (q.stat().st_mtime_ns, q.read_bytes()) for q in done} == done


def test_measure_positions_takes_the_angle_from_the_particle_positions(tmp_path, cli, setup):
    from gingercal.doe.scene_task import prepare_task

    design, mats, clump = setup
    task, scene, observable, _ = prepare_task(["e1", "f3"], mats, "repose", clump, None, None, "left", None, None,
                                              measure="positions")
    assert (scene, observable) == ("repose", "angle_positions_left_deg")
    with pytest.raises(InputError, match="--measure 'photo': expected image or positions"):
        prepare_task(["e1", "f3"], mats, "repose", clump, None, None, "pooled", None, None, measure="photo")
    with pytest.raises(InputError, match="only the repose scene has a choice of measure"):
        prepare_task(["e1"], mats, "drop", clump, None, None, "pooled", None, None, measure="positions")
    r = _run(cli, design, mats, clump, tmp_path / "out", "--measure", "positions")
    assert r.exit_code == 0, r.stdout + r.stderr
    doc = read_json(tmp_path / "out" / "optimise_run.json")
    assert doc["observable"] == "angle_positions_deg"
    got = {rid: v["mean"] if isinstance(v, dict) else v for rid, v in doc["responses"].items()}
    assert got
    for run in doc["runs"]:
        res = read_json(tmp_path / "out" / "runs" / run["run"] / "result.json")["result"]
        if run["run_id"] in got:
            assert res["observables"]["angle_positions_deg"] == pytest.approx(got[run["run_id"]])
