"""The generic scene file (`simulate custom`): a strict schema, timed wall motions, stop criteria, known answers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gingercal.dem.contact_params import MaterialTable, PairSpec, SolidSpec
from gingercal.dem.settings import EngineSettings
from gingercal.dem.state import ClumpTemplate
from gingercal.errors import FileFormatError
from gingercal.scenes import custom
from gingercal.scenes.base import options_from_mapping, pieces_from, repeat_rng, scene_materials
from gingercal.scenes.runner import read_scene_file

GINGER = SolidSpec("ginger", 1094.7, 2.97e6, 0.46, 1.02e6)
STEEL = SolidSpec("steel", 7850.0, 2.06e11, 0.30, 7.9e10)
TABLE = MaterialTable((GINGER, STEEL), {(0, 0): PairSpec(0.416, 0.5, 0.1), (0, 1): PairSpec(0.439, 0.5, 0.1)})
R = 0.01
HEAD = 'format = "gingercal.scene"\nformat_version = 1\nscene = "custom"\n'
FLOOR = '[[walls]]\ntype = "plane"\npoint = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 1.0]\n'
# a box that holds the sphere only within 2 mm of its axis, dropped from 0.5-2.5 mm above the floor
INSERT = ('[[insert]]\nregion = "box"\nlo = [-0.012, -0.012, 0.0005]\nhi = [0.012, 0.012, 0.0225]\ncount = 1\n')
STOP = '[stop]\ntime = 0.5\nrest_energy = 1e-13\nrest_hold = 0.02\nrest_rotation = true\n'


def scene(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(HEAD + text)
    return p


def run(options: dict, seed: int = 1):
    opts = options_from_mapping(custom.CustomOptions, options, "test scene")
    return custom.run_repeat(pieces_from(ClumpTemplate.sphere(R, GINGER.density)), scene_materials(TABLE), opts,
                             EngineSettings(), repeat_rng(seed, 0))


def static_overlap() -> float:
    """Hertz overlap of a sphere resting under its weight: (4/3) E* sqrt(R) delta^(3/2) = m g."""
    m = 4.0 / 3.0 * math.pi * R ** 3 * GINGER.density
    e_star = TABLE.arrays()["E_star"][0, 1]
    return (3.0 * m * 9.81 / (4.0 * e_star * math.sqrt(R))) ** (2.0 / 3.0)


# -- schema ---------------------------------------------------------------------------------


@pytest.mark.parametrize("text, match", [
    (FLOOR + 'colour = "red"\n' + INSERT + STOP, r"walls\[0\] \(plane\) has unknown key\(s\) colour"),
    (FLOOR + INSERT + "speed = 1.0\n" + STOP, r"insert\[0\] \(box\) has unknown key\(s\) speed"),
    (FLOOR + INSERT + STOP + "rest_hodl = 0.1\n", r"\[stop\] has unknown key\(s\) rest_hodl"),
    (FLOOR + INSERT + STOP + '[output]\nreport = ["time"]\nbins = 3\n', r"\[output\] has unknown key\(s\) bins"),
    (FLOOR + INSERT + STOP + "[gravity]\nz = -9.81\n", r"unknown key\(s\) gravity"),
    (FLOOR + INSERT + "[stop]\nrest_energy = 1e-6\n", r"\[stop\] is missing time"),
    (FLOOR + INSERT, r"\[stop\] with time .* is required"),
    ('[[walls]]\ntype = "sphere"\n' + INSERT + STOP, r"walls\[0\]\.type is 'sphere', expected one of plane, "
                                                      "rectangle, cylinder, mesh"),
    ('[[walls]]\ntype = "mesh"\npath = "no_such.stl"\nunits = "mm"\n' + INSERT + STOP,
     r"walls\[0\]\.path: mesh file .*no_such\.stl does not exist"),
    (FLOOR + INSERT.replace("count = 1", "count = 1\nvelocity = [0.0, 0.0]") + STOP,
     r"insert\[0\]\.velocity must be 3 finite numbers \(m/s\)"),
    ('[[walls]]\ntype = "cylinder"\ncentre = [0, 0, 0]\naxis = [0, 0, 1]\nradius = -0.1\nlength = 1.0\n' + INSERT + STOP,
     r"walls\[0\]\.radius must be a finite number > 0 \(m\)"),
    (FLOOR.replace("[0.0, 0.0, 1.0]\n", "[0.0, 0.0, 1.0]\nvelocity = [0.1, 0, 0]\n") + INSERT + STOP
     + "after_motion = true\n", r"after_motion needs every motion to end, but walls\[0\] has no stop time"),
    (FLOOR + INSERT + INSERT + STOP, r"insert\[0\] and insert\[1\] overlap"),
    (FLOOR + STOP, r"needs at least one \[\[insert\]\]"),
    (FLOOR + INSERT + STOP + '[output]\nreport = ["box"]\n', r"asks for box but \[output.box\]"),
])
def test_scene_file_errors_name_the_file_and_the_key(tmp_path, text, match):
    p = scene(tmp_path, text)
    with pytest.raises(FileFormatError, match=match) as err:
        read_scene_file(p)
    msg = str(err.value)
    assert msg.startswith(str(p)) and "\n" not in msg


def test_the_custom_tables_are_refused_in_a_builtin_scene(tmp_path):
    p = tmp_path / "d.toml"
    p.write_text(HEAD.replace('"custom"', '"drop"') + FLOOR)
    with pytest.raises(FileFormatError, match=r'unknown key\(s\) walls.*only with scene = "custom"'):
        read_scene_file(p)


def test_a_mesh_wall_is_read_relative_to_the_scene_file(tmp_path):
    import trimesh

    (tmp_path / "meshes").mkdir()
    # a 400 mm square floor of two triangles, in mm
    v = np.array([[-200.0, -200.0, 0.0], [200.0, -200.0, 0.0], [200.0, 200.0, 0.0], [-200.0, 200.0, 0.0]])
    trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False).export(tmp_path / "meshes" / "floor.stl")
    p = scene(tmp_path, '[[walls]]\ntype = "mesh"\npath = "meshes/floor.stl"\nunits = "mm"\n' + INSERT + STOP)
    name, opts, engine = read_scene_file(p)
    w = opts["walls"][0]
    assert name == "custom" and Path(w["path"]) == (tmp_path / "meshes" / "floor.stl").resolve()
    assert len(w["sha256"]) == 64
    # the sphere rests on the mesh as on a plane (tolerance and value: see the plane test below)
    res = run(opts)
    assert res.observables["com_z_mean"] == pytest.approx(R - static_overlap(), abs=0.01 * static_overlap())


def test_the_shipped_hopper_example_reads():
    root = Path(__file__).resolve().parents[1]
    name, opts, _ = read_scene_file(root / "samples" / "scenes" / "hopper.toml")
    o = options_from_mapping(custom.CustomOptions, opts, "hopper")
    assert name == "custom" and len(o.walls) == 6 and o.insert[0].count == 60
    gate = o.walls[-1]
    assert gate.name == "gate" and gate.velocity == (0.5, 0.0, 0.0) and (gate.start, gate.stop) == (1.0, 1.6)
    assert o.stop.after_motion and o.output.report == ("time", "kinetic_energy", "com", "box", "pile_angle")


# -- known answers --------------------------------------------------------------------------


def options(tmp_path, text):
    return read_scene_file(scene(tmp_path, text))[1]


def test_a_sphere_dropped_on_a_plane_rests_at_r_minus_the_hertz_overlap(tmp_path):
    res = run(options(tmp_path, FLOOR + INSERT + STOP))
    o = res.observables
    delta = static_overlap()  # 20.0 um for a 10 mm ginger sphere on steel
    # at rest the damping and the friction vanish: z = r - delta_static, within 1 % of delta (0.2 um)
    assert o["com_z_mean"] == pytest.approx(R - delta, abs=0.01 * delta)
    # it stopped at rest, well before stop.time, and says when
    assert math.isfinite(o["time_to_rest"]) and o["simulated_time"] < 0.5
    assert o["simulated_time"] - o["time_to_rest"] == pytest.approx(0.02, abs=0.006)
    assert o["kinetic_energy"] < 1e-13 and o["count"] == 1 and o["com_z_sd"] == 0.0
    assert not res.flags


def test_a_plate_moves_exactly_between_its_start_and_stop(tmp_path):
    plate = ('[[walls]]\ntype = "rectangle"\nname = "plate"\ncentre = [0.3, 0.0, 0.1]\nnormal = [0.0, 0.0, 1.0]\n'
             'axis1 = [1.0, 0.0, 0.0]\nsize = [0.1, 0.1]\nvelocity = [0.1, 0.0, -0.05]\nstart = 0.013\nstop = 0.0571\n'
             '[[walls]]\ntype = "rectangle"\nname = "turner"\ncentre = [-0.3, 0.0, 0.1]\nnormal = [0.0, 0.0, 1.0]\n'
             'axis1 = [1.0, 0.0, 0.0]\nsize = [0.1, 0.1]\nangular_velocity = [0.0, 2.0, 0.0]\nstart = 0.02\n'
             'stop = 0.07\n')
    stop = "[stop]\ntime = 0.1\n"
    res = run(options(tmp_path, FLOOR + plate + INSERT + stop))
    walls = {w["name"]: w for w in res.info["walls"]}
    dt = res.info["time_step"]
    v = np.array([0.1, 0.0, -0.05])
    # displaced by v (stop - start) within one step's motion |v| dt
    err = np.linalg.norm(np.array(walls["plate"]["displacement"]) - v * (0.0571 - 0.013))
    assert err <= np.linalg.norm(v) * dt
    # turned by omega (stop - start) = 0.1 rad within one step's turn, about its own centre (it stays put)
    assert math.radians(walls["turner"]["rotation_deg"]) == pytest.approx(2.0 * 0.05, abs=2.0 * dt)
    assert np.allclose(walls["turner"]["displacement"], 0.0)
    assert res.observables["simulated_time"] == pytest.approx(0.1, abs=dt)
    assert math.isnan(res.observables["time_to_rest"])  # no rest criterion: it ran to stop.time


def test_outputs_count_the_pieces_in_a_box_and_leave_out_what_was_not_asked(tmp_path):
    out = ('[output]\nreport = ["box"]\nbox = { lo = [-0.05, -0.05, -0.01], hi = [0.05, 0.05, 0.05] }\n')
    res = run(options(tmp_path, FLOOR + INSERT + "[stop]\ntime = 0.05\n" + out))
    assert res.observables == {"count": 1.0, "count_in_box": 1.0, "fraction_in_box": 1.0}


def test_simulate_custom_writes_the_result_and_resumes(tmp_path, cli):
    from test_simulate_cli import sphere_clump

    from gingercal.io.atomic import read_json

    mats = tmp_path / "materials.toml"
    assert cli("materials", "init", mats).exit_code == 0
    clump = sphere_clump(tmp_path / "sphere.clump.json", R=R)
    p = scene(tmp_path, FLOOR + INSERT + STOP)
    args = ("simulate", "custom", "--scene-file", p, "--clump", clump, "--materials", mats, "--repeats", "2",
            "--out", tmp_path / "run")
    r = cli(*args)
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "com_z_mean" in r.stdout and "count_in_box" not in r.stdout  # not asked for: not in the table
    doc = read_json(tmp_path / "run" / "result.json", expected_format="gingercal.simulation")
    assert doc["scene"] == "custom" and doc["n_repeats"] == 2
    assert doc["options"]["stop"]["time"] == 0.5 and doc["options"]["walls"][0]["type"] == "plane"
    z = doc["observables"]["com_z_mean"]
    assert z["n"] == 2 and z["mean"] == pytest.approx(R - static_overlap(), abs=0.01 * static_overlap())
    r2 = cli(*args)
    assert r2.exit_code == 0 and read_json(tmp_path / "run" / "result.json")["resumed_repeats"] == 2


def test_a_region_that_cuts_a_wall_is_refused(tmp_path):
    from gingercal.errors import InputError

    # a plate through the middle of the insertion box: the insertion does not see walls, the scene checks
    plate = ('[[walls]]\ntype = "rectangle"\nname = "shelf"\ncentre = [0.0, 0.0, 0.012]\nnormal = [0.0, 0.0, 1.0]\n'
             'axis1 = [1.0, 0.0, 0.0]\nsize = [0.1, 0.1]\n')
    with pytest.raises(InputError, match=r"1 sphere\(s\) inserted by insert\[0\] cut wall 'shelf'"):
        run(options(tmp_path, FLOOR + plate + INSERT + STOP))
    # the same plate beside the box is no obstacle (its edge at x = 32 mm, the sphere reaching x = 12 mm at most)
    clear = plate.replace("[0.0, 0.0, 0.012]", "[0.082, 0.0, 0.012]")
    assert run(options(tmp_path, FLOOR + clear + INSERT + "[stop]\ntime = 0.01\n")).observables["count"] == 1
