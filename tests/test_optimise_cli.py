"""``gingercal optimise design|fit`` end to end through the CLI: files, JSON, plots, errors."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from gingercal.io.design_csv import read_csv_table


def _fill(path, out, response, fn):
    """Copy a design CSV, filling ``response`` with fn(coded row dict)."""
    lines = path.read_text().splitlines()
    head = [l for l in lines if l.startswith("#")]
    rows = list(csv.reader([l for l in lines if not l.startswith("#")]))
    cols = rows[0]
    j = cols.index(response)
    for r in rows[1:]:
        coded = {c[:-6]: float(v) for c, v in zip(cols, r) if c.endswith("_coded")}
        r[j] = repr(fn(coded))
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    out.write_text("\n".join(head) + "\n" + buf.getvalue())
    return out


def test_design_box_behnken_writes_csv(cli, tmp_path):
    out = tmp_path / "bbd.csv"
    r = cli("optimise", "design", "box-behnken", "--factor", "e1=0.25:0.45", "--factor", "f3=0.47:0.67",
            "--factor", "f4=0.42:0.62", "--response", "theta1_deg", "--seed", "7", "--out", out,
            "--json", tmp_path / "d.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "box-behnken design, 17 runs" in r.stdout
    t = read_csv_table(out)
    assert t.header["format"] == "gingercal.design" and t.header["provenance"]["command"] == "optimise design"
    assert len(t.rows) == 17 and t.column("theta1_deg") == [""] * 17
    assert json.loads((tmp_path / "d.json").read_text())["n_runs"] == 17
    # same seed, same file content apart from the creation time
    out2 = tmp_path / "bbd2.csv"
    cli("optimise", "design", "box-behnken", "--factor", "e1=0.25:0.45", "--factor", "f3=0.47:0.67",
        "--factor", "f4=0.42:0.62", "--response", "theta1_deg", "--seed", "7", "--out", out2)
    assert read_csv_table(out2).rows == t.rows
    r = cli("optimise", "design", "box-behnken", "--factor", "e1=0.25:0.45", "--out", out)
    assert r.exit_code == 3 and "already exists" in r.stderr


def test_design_from_toml(cli, tmp_path):
    t = tmp_path / "d.toml"
    t.write_text('[design]\nkind = "central-composite"\nalpha = "face"\ncentre_points = 3\n'
                 '[factors.a]\nlow = 1\nhigh = 2\n[factors.b]\nlow = 10\nhigh = 20\nunit = "mm"\n')
    r = cli("optimise", "design", "--config", t, "--out", tmp_path / "c.csv")
    assert r.exit_code == 0, r.stderr
    tab = read_csv_table(tmp_path / "c.csv")
    assert len(tab.rows) == 11 and tab.header["factors"][1]["unit"] == "mm"


def test_path_then_box_behnken_then_fit_and_solve(cli, tmp_path):
    """The lab's procedure: path, best step as the centre, Box–Behnken, quadratic fit, solve θ = 28.6."""
    path = tmp_path / "path.csv"
    r = cli("optimise", "design", "steepest-ascent", "--factor", "e1=0.15:0.65", "--factor", "f3=0.37:0.87",
            "--factor", "f4=0.32:0.82", "--steps", "6", "--response", "theta1_deg", "--out", path)
    assert r.exit_code == 0, r.stderr
    theta = iter([29.94, 29.69, 29.42, 29.60, 30.54, 31.09])  # method.md's published path, in step order
    _fill(path, tmp_path / "path_res.csv", "theta1_deg", lambda c: next(theta))
    bbd = tmp_path / "bbd.csv"
    r = cli("optimise", "design", "box-behnken", "--from-path", tmp_path / "path_res.csv", "--path-response",
            "theta1_deg", "--target", "28.6", "--response", "theta1_deg", "--out", bbd)
    assert r.exit_code == 0, r.stderr
    assert "step 3 has the smallest error" in r.stdout
    h = read_csv_table(bbd).header
    assert [(f["name"], f["low"], f["high"]) for f in h["factors"]] == [
        ("e1", 0.25, 0.45), ("f3", pytest.approx(0.47), pytest.approx(0.67)), ("f4", pytest.approx(0.42), 0.62)]
    assert h["parameters"]["path_step"] == 3
    rng = np.random.default_rng(0)
    truth = lambda c: (29.4 + 0.3 * c["e1"] + 0.8 * c["f3"] + 0.5 * c["f4"] + 0.2 * c["e1"] * c["f3"]  # noqa: E731
                       + 0.35 * c["e1"] ** 2 + 0.25 * c["f3"] ** 2 - 0.2 * c["f4"] ** 2 + rng.normal(0, 0.05))
    res = _fill(bbd, tmp_path / "bbd_res.csv", "theta1_deg", truth)
    js = tmp_path / "fit.json"
    r = cli("optimise", "fit", res, "--factors", "e1,f3,f4", "--response", "theta1_deg", "--target", "28.6",
            "--starts", "16", "--json", js, "--plots", tmp_path / "plots")
    assert r.exit_code == 0, r.stdout + r.stderr
    for text in ("Fit summary", "Lack-of-fit tests", "Model summary statistics", "ANOVA, full quadratic model",
                 "Coefficients, full model", "Recommended solution"):
        assert text in r.stdout
    doc = json.loads(js.read_text())
    assert doc["format"] == "gingercal.rsm_fit" and doc["model_order"] == "quadratic"
    assert doc["factors"][0]["coding"] == "design file"
    sol = doc["solution"]
    assert sol["predicted"] == pytest.approx(28.6, abs=1e-3) and doc["feasible"] is True
    assert set(sol) >= {"factors", "predicted", "prediction_interval", "desirability"}
    for name, lo, hi in (("e1", 0.25, 0.45), ("f3", 0.47, 0.67), ("f4", 0.42, 0.62)):
        assert lo - 1e-9 <= sol["factors"][name] <= hi + 1e-9
    assert doc["solution_set"]["n"] > 100
    names = {p.split("/")[-1] for p in doc["plots"]}
    assert names == {"surface_e1_f3.png", "surface_e1_f4.png", "surface_f3_f4.png", "predicted_vs_actual.png",
                     "residuals.png", "solution_set.png"}
    for p in doc["plots"]:
        assert open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    # Regression: the table of distinct solutions said "(11)" over ten rows; it names what it shows.
    n_sol = len(doc["solutions"])
    part = r.stdout.split("Distinct solutions of the multi-start search")[1].split("└")[0]
    shown = sum(1 for ln in part.splitlines() if ln.startswith("│"))
    assert shown == min(n_sol, 10)
    flat = " ".join(r.stdout.split())   # the title may wrap
    assert (f"search: 10 of {n_sol} (all in --json)" if n_sol > 10 else f"search ({n_sol})") in flat


def test_fit_errors_exit_codes(cli, tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("a,b,y\n-1,-1,1\n1,-1,2\n-1,1,3\n1,1,\n0,0,3\n")
    r = cli("optimise", "fit", p, "--factors", "a,c", "--response", "y")
    assert r.exit_code == 3 and "no column 'c'" in r.stderr
    r = cli("optimise", "fit", p, "--factors", "a,b", "--response", "y")
    assert r.exit_code == 3 and "line 5, column 'y': value missing" in r.stderr
    r = cli("optimise", "fit", tmp_path / "none.csv", "--factors", "a,b", "--response", "y")
    assert r.exit_code == 4 and "file not found" in r.stderr
    r = cli("optimise", "fit", p, "--factors", "a,b", "--response", "y", "--target", "1", "--maximise")
    assert r.exit_code == 3


def test_design_help_names_the_toml_tables(cli):
    # Regression: "[design], [factors.NAME]" in the help was read as rich markup and printed as "(, )".
    r = cli("optimise", "design", "--help")
    assert r.exit_code == 0
    assert "factors.NAME" in r.stdout and "(, )" not in r.stdout


def test_unreachable_target_names_the_nearest_point(cli, tmp_path):
    # y = 10 + a + b on a 2^2 factorial with centres: the largest reachable value is 12 at (+1, +1).
    p = tmp_path / "res.csv"
    rows = [(-1, -1), (1, -1), (-1, 1), (1, 1), (0, 0), (0, 0), (0, 0)]
    p.write_text("a,b,y\n" + "".join(f"{a},{b},{10 + a + b + 0.01 * i * (-1) ** i}\n"
                                      for i, (a, b) in enumerate(rows)))
    r = cli("optimise", "fit", p, "--factors", "a,b", "--response", "y", "--model", "linear", "--target", "20",
            "--starts", "8")
    # an unreachable target is a ConvergenceError (exit 5) after the tables, naming the reachable range
    assert r.exit_code == 5, r.stderr
    flat = " ".join(r.stdout.split())
    err = " ".join(r.stderr.split())
    assert "Target not reachable" in flat and "outside what the model reaches" in err
    import re

    lo, hi = map(float, re.search(r"inside the bounds, (\S+) to (\S+) \(nearest", err).groups())
    assert lo == pytest.approx(8.0, abs=0.05) and hi == pytest.approx(12.0, abs=0.05)  # 10 ∓ 2, noise ±0.01·6
    # the title's count is separated from the words (regression: "search(2)")
    assert "search(" not in flat
