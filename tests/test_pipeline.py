"""`gingercal pipeline`: the bench half on the samples, a strict lab file, cached reruns."""

from __future__ import annotations

import json
import shutil

import pytest

from gingercal.errors import FileFormatError
from gingercal.io.materials import read_materials
from gingercal.pipeline import read_manifest, run_pipeline

TESTS = ["compression", "restitution", "sliding", "rolling", "pp-restitution", "pp-sliding", "pp-rolling"]


def test_bench_manifest_end_to_end_on_samples(cli, samples, tmp_path):
    out = tmp_path / "results"
    r = cli("pipeline", samples / "pipeline.toml", "--out", out, "--json", tmp_path / "s.json")
    assert r.exit_code == 0, r.stderr
    m = read_materials(out / "materials.toml")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["format"] == "gingercal.pipeline-summary" and summary["format_version"] == 2
    names = [s["step"] for s in summary["steps"]]
    assert names == [f"bench.{t}" for t in TESTS] + ["materials", "final-materials", "report"]
    assert all(s["status"] == "ran" for s in summary["steps"])
    assert json.loads((tmp_path / "s.json").read_text())["steps"] == summary["steps"]
    for t in TESTS:
        d = json.loads((out / "calibration" / t / "calibration.json").read_text())
        assert d["format"] == "gingercal.calibration" and d["test"] == t
        # every value a test writes to materials is the calibration's value
        for key, param in d["materials"]["written"].items():
            section, prop = key.rsplit(".", 1)
            v = getattr(m.particle, prop) if section == "particle" else getattr(m.contact(section.split(".", 1)[1]),
                                                                                 prop)
            assert v.value == d["parameters"][param]["value"]
            assert v.command == f"calibrate {t}" and v.input_sha256 == d["inputs"]["bench_csv"]["sha256"]
    ps, pp = m.contact("particle-steel"), m.contact("particle-particle")
    assert round(ps.restitution.value, 3) == 0.439
    assert round(ps.sliding_friction.value, 3) == 0.482
    assert round(ps.rolling_friction.value, 3) == 0.308
    assert (round(m.particle.poisson_ratio.value, 2), round(m.particle.youngs_modulus.value / 1e6, 2),
            round(m.particle.shear_modulus.value / 1e6, 2)) == (0.46, 2.97, 1.02)
    assert 0.15 <= pp.restitution.value <= 0.65 and 0.37 <= pp.sliding_friction.value <= 0.87
    assert 0.32 <= pp.rolling_friction.value <= 0.82
    # walls were not touched by any bench test
    assert m.walls["steel"].youngs_modulus.value == 2.06e11 and m.warnings() == []
    assert (out / "report.html").is_file() and "Materials" in (out / "report.md").read_text()
    assert "restitution" in r.stdout and "cached" not in r.stdout


def test_rerun_does_no_work_and_writes_the_same_files(samples, tmp_path):
    out = tmp_path / "results"
    run_pipeline(samples / "pipeline.toml", out)
    first = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    again = run_pipeline(samples / "pipeline.toml", out)
    assert again.ran == ["report"]
    assert all(s.status == "cached" for s in again.steps[:-1])
    second = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert set(first) == set(second)
    changed = {str(k) for k in first if first[k] != second[k]}
    assert changed <= {"summary.json", "report.md", "report.html"}, changed


def test_editing_one_csv_reruns_only_its_downstream_steps(samples, tmp_path):
    lab = tmp_path / "lab"
    shutil.copytree(samples / "bench", lab / "bench")
    shutil.copy(samples / "pipeline.toml", lab / "pipeline.toml")
    out = tmp_path / "out"
    run_pipeline(lab / "pipeline.toml", out)
    csv = lab / "bench" / "pp_sliding.csv"
    lines = csv.read_text().splitlines()
    lines[-1] = lines[-1].replace(lines[-1].split(",")[-1], "33.0")
    csv.write_text("\n".join(lines) + "\n")
    r = run_pipeline(lab / "pipeline.toml", out)
    # pp-sliding feeds the final materials file only; the particle-steel materials are untouched
    assert r.ran == ["bench.pp-sliding", "final-materials", "report"]
    csv = lab / "bench" / "restitution.csv"
    csv.write_text(csv.read_text().replace("200.0,43.0", "200.0,44.0", 1))
    r = run_pipeline(lab / "pipeline.toml", out)
    assert r.ran == ["bench.restitution", "materials", "final-materials", "report"]


def test_subset_manifest_and_materials_base(samples, tmp_path):
    shutil.copy(samples / "bench" / "restitution.csv", tmp_path / "r.csv")
    base = tmp_path / "base.toml"
    run_pipeline(samples / "pipeline.toml", tmp_path / "first")
    shutil.copy(tmp_path / "first" / "materials.toml", base)
    (tmp_path / "p.toml").write_text(
        'format = "gingercal.pipeline"\nformat_version = 1\n[materials]\nbase = "base.toml"\n'
        '[bench.restitution]\ncsv = "r.csv"\n')
    r = run_pipeline(tmp_path / "p.toml", tmp_path / "out")
    assert r.ran == ["bench.restitution", "materials", "final-materials", "report"]
    m = read_materials(tmp_path / "out" / "materials.toml")
    # the base's compression values survive; the restitution one is re-done from r.csv (relative to p.toml)
    assert m.particle.poisson_ratio.command == "calibrate compression"
    assert m.contact("particle-steel").restitution.input == str(tmp_path / "r.csv")


HEAD = 'format = "gingercal.pipeline"\nformat_version = 1\n'


@pytest.mark.parametrize(
    "text,msg",
    [
        (HEAD + "[fill]\nmesh = \"a.stl\"\n", "fill.mesh = 'a.stl': file not found"),
        (HEAD + "[fill]\nmesh = \"r.csv\"\nmax_sphere = 3\n", "unknown key(s) max_sphere"),
        (HEAD + "[simulate]\nscene = 1\n", "unknown key(s) simulate"),
        ('format = "gingercal.materials"\nformat_version = 1\n', "expected 'gingercal.pipeline'"),
        ('format = "gingercal.pipeline"\nformat_version = 2\n', "reads 1"),
        (HEAD + '[bench.rolling]\ncsv = "r.csv"\nformula = "x"\n', "expected one of lab, energy"),
        (HEAD + "[bench.sliding]\ndrop_bad_rows = true\n", "missing 'csv'"),
        (HEAD + '[bench.sliding]\ncsv = "r.csv"\ndrop_bad_rows = 1\n', "drop_bad_rows must be true or false"),
        (HEAD + '[materials]\nbase = "nope.toml"\n', "file not found"),
        (HEAD + '[bench.sliding]\ncsv = "r.csv"\n[check]\ntests = ["sliding"]\n', "[check] needs [fill] too"),
        (HEAD + '[fill]\nmesh = "r.csv"\n[bench.sliding]\ncsv = "r.csv"\n[check]\ntests = ["rolling"]\n',
         "check.tests names rolling without its [bench.rolling]"),
        (HEAD + '[fill]\nmesh = "r.csv"\n[bench.sliding]\ncsv = "r.csv"\n[check]\ntests = ["slide"]\n',
         "check.tests entry is 'slide'; expected one of restitution, sliding, rolling"),
        (HEAD + '[fill]\nmesh = "r.csv"\n[scene]\ncount = 10\ncylinder_diametre = 0.1\n',
         "unknown option(s) cylinder_diametre"),
        (HEAD + '[fill]\nmesh = "r.csv"\n[scene]\n[ascent]\nfactors = { e1 = "pp-restitution", f3 = [0.3, 0.5], '
                'f4 = [0.3, 0.5] }\n', "there is no [bench.pp-restitution]"),
        (HEAD + '[fill]\nmesh = "r.csv"\n[scene]\n[ascent]\nfactors = { e1 = [0.5, 0.3], f3 = [0.3, 0.5], '
                'f4 = [0.3, 0.5] }\n', "ascent.factors.e1 must be [low, high] with low < high"),
        (HEAD + '[fit]\n', "[fit] needs [bbd] too"),
        (HEAD + '[run]\nworkers = -1\n', "run.workers must be an integer"),
        ("format = [", "not valid TOML"),
    ],
)
def test_strict_manifest(tmp_path, text, msg):
    (tmp_path / "r.csv").write_text("critical_angle_deg\n25\n")
    p = tmp_path / "p.toml"
    p.write_text(text)
    with pytest.raises(FileFormatError) as ei:
        read_manifest(p)
    assert msg in str(ei.value) and str(p) in str(ei.value)


def test_failing_step_names_the_step_and_keeps_finished_ones(samples, tmp_path):
    from gingercal.pipeline import PipelineError

    shutil.copy(samples / "bench" / "restitution.csv", tmp_path / "e.csv")
    (tmp_path / "r.csv").write_text("critical_angle_deg\n25\n95\n")
    (tmp_path / "p.toml").write_text(HEAD + '[bench.restitution]\ncsv = "e.csv"\n[bench.sliding]\ncsv = "r.csv"\n')
    with pytest.raises(PipelineError, match=r"step bench.sliding \(\[bench.sliding\] of .*p.toml\).*line 3") as ei:
        run_pipeline(tmp_path / "p.toml", tmp_path / "out")
    assert ei.value.step == "bench.sliding" and ei.value.exit_code == 3
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [(s["step"], s["status"]) for s in summary["steps"]] == [("bench.restitution", "ran"),
                                                                     ("bench.sliding", "failed")]
    assert (tmp_path / "out" / "calibration" / "restitution" / "step.json").is_file()
    # mended, the finished step is not redone
    (tmp_path / "r.csv").write_text("critical_angle_deg\n25\n26\n")
    r = run_pipeline(tmp_path / "p.toml", tmp_path / "out")
    assert r.ran == ["bench.sliding", "materials", "final-materials", "report"]


def test_until_and_from(samples, tmp_path):
    out = tmp_path / "out"
    r = run_pipeline(samples / "pipeline.toml", out, until="bench")
    assert r.ran == [f"bench.{t}" for t in TESTS] and not (out / "report.html").exists()
    assert [s.status for s in r.steps[-2:]] == ["not run", "not run"]
    r = run_pipeline(samples / "pipeline.toml", out, from_step="materials")
    assert r.ran == ["materials", "final-materials", "report"]
    with pytest.raises(Exception, match="--until 'nope': not a step"):
        run_pipeline(samples / "pipeline.toml", out, until="nope")
    from gingercal.pipeline import PipelineError

    with pytest.raises(PipelineError, match="has no finished result for its present inputs, so --from"):
        run_pipeline(samples / "pipeline.toml", tmp_path / "fresh", from_step="materials")


def test_cli_prints_the_overview_and_materials(cli, samples, tmp_path, monkeypatch):
    from gingercal.cli import console as cons

    monkeypatch.setattr(cons.console, "width", 100)
    r = cli("pipeline", samples / "pipeline.toml", "--out", tmp_path / "out")
    assert r.exit_code == 0, r.stderr
    assert max(len(ln) for ln in r.stdout.splitlines()) <= 100
    assert "bench.pp-rolling" in r.stdout and "particle-steel" in r.stdout
    r = cli("pipeline", samples / "pipeline.toml", "--out", tmp_path / "out", "--until", "nope")
    assert r.exit_code == 3 and "--until 'nope': not a step" in r.stderr


@pytest.mark.parametrize("name", ["lab.toml", "lab_full.toml", "pipeline.toml"])
def test_shipped_lab_files_parse(samples, name):
    m = read_manifest(samples / name)
    assert len(m.bench) == 7
    if name != "pipeline.toml":
        assert m.fill and m.check and m.repose_image and m.ascent and m.bbd and m.fit and m.validate and m.diagnose
        assert m.ascent.factors == {"e1": "pp-restitution", "f3": "pp-sliding", "f4": "pp-rolling"}
