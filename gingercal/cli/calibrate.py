"""``gingercal calibrate …``: one bench-test calibration per subcommand (parse, call the library, render)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.markup import escape

from gingercal import api
from gingercal.cli.console import console, emit_json, err_console, note, table
from gingercal.errors import InputError

calibrate_app = typer.Typer(
    help="Calibrate material and contact parameters from bench-test CSVs (one row per repeat).",
    no_args_is_help=True,
)

_CSV = typer.Argument(..., help="Bench CSV, one row per repeat; units in the column names (_mm, _deg, _n).")
_JSON = typer.Option(None, "--json", help="Write the gingercal.calibration JSON here.")
_UPDATE = typer.Option(None, "--update", help="Update this materials.toml in place (atomically) with the "
                                               "values this test gives, with provenance.")
_DROP = typer.Option(False, "--drop-bad-rows", help="Leave out bad rows (reported by line) instead of refusing.")
_SIM = typer.Option(None, "--simulate", help="Also simulate the test with this clump or population and the bench "
                                             "value as DEM input; report simulated vs measured.")
_MATS = typer.Option(None, "--materials", help="With --simulate: the materials file of the other DEM inputs.")
_REPEATS = typer.Option(10, "--repeats", help="With --simulate: simulated repeats.")
_SEED = typer.Option(0, "--seed", help="With --simulate: seed of the orientations.")
_SIM_OUT = typer.Option(None, "--sim-out", help="With --simulate: folder for the simulation's result.json and "
                                                "repeats (a rerun resumes).")
_SET = typer.Option(None, "--set", help="With --simulate: scene option KEY=VALUE (repeatable).")
_INV = typer.Option(False, "--inverse", help="With --simulate: find the DEM input whose simulated observable "
                                             "matches the bench mean (with --update: write it there).")
_TOL = typer.Option(0.25, "--tolerance", help="With --inverse: stop within this fraction of the bench mean's "
                                              "95 % CI half-width.")


def _inverse(test: str, csv: Path, pieces: Path, materials: Optional[Path], repeats: int, seed: int,
             sim_out: Optional[Path], sets: Optional[list], bench_options: dict, tolerance: float,
             update: Optional[Path], json_path: Optional[Path]) -> None:
    from gingercal.cli.simulate import parse_sets, scene_progress

    if materials is None:
        raise InputError("--inverse needs --materials (the file of the other DEM inputs)")
    with scene_progress(f"{test} --inverse", None) as progress:
        r = api.invert_bench(test, csv, pieces, materials, repeats, seed, tolerance, bench_options=bench_options,
                             scene_options=parse_sets(sets), out=sim_out, update=update, progress=progress)
    scale, shown = (1e3, "mm") if r.unit == "m" else (1.0, r.unit)
    console.print(table(f"Inverse calibration: {r.prop} from the {test} test ({pieces}, {repeats} repeats per trial)",
                        ["trial", r.prop, f"simulated {r.observable} ({shown})"],
                        [[i, t.x, t.f * scale] for i, t in enumerate(r.trials)],
                        caption="the same seeds (orientations) at every trial (common random numbers)"))
    console.print(table("Result", ["quantity", "value", "95 % CI"], [
        [f"{r.prop} (DEM input)", r.value, list(r.ci95)],
        [f"bench {r.observable} ({shown})", r.target * scale, [x * scale for x in r.target_ci95]],
        [f"simulated {r.observable} ({shown})", r.simulated * scale, [x * scale for x in r.simulated_ci95]],
        [f"{r.prop} from the bench formula", r.bench_value, None],
    ], caption=f"matched within the bench 95 % CI: {'yes' if r.matched else 'no'}; tolerance {r.tolerance * scale:.3g} "
               f"{shown}"))
    for ch in r.materials_changes:
        console.print(f"materials {update}: changed {ch}")
    if update is not None and not r.matched:
        note(f"{update} not changed: no trial matched the bench within its 95 % CI")
    emit_json(json_path, r.to_json())


def _simulate(test: str, csv: Path, pieces: Path, materials: Optional[Path], repeats: int, seed: int,
              sim_out: Optional[Path], sets: Optional[list], bench_options: dict, json_path: Optional[Path]) -> None:
    from gingercal.cli.simulate import parse_sets, render_run, scene_progress

    if materials is None:
        raise InputError("--simulate needs --materials (the file of the other DEM inputs)")
    with scene_progress(f"{test} --simulate", repeats) as progress:
        r = api.simulate_bench(test, csv, pieces, materials, repeats, seed, bench_options, parse_sets(sets),
                               out=sim_out, progress=progress)
    render_run(r.run)
    (prop, value), = r.dem_input.items()
    unit = r.unit
    scale, shown = (1e3, "mm") if unit == "m" else (1.0, unit)
    console.print(table(
        f"Simulated vs measured: {r.run.title} ({pieces}, {len(r.run.repeats)} repeats)",
        ["quantity", "measured (bench)", "simulated", "relative error %"],
        [[f"{r.observable} ({shown})", r.measured * scale, r.simulated * scale, 100 * r.observable_error],
         *_partner_rows(r, scale, shown),
         [f"{prop} (DEM input {value:.4g}, {r.pair})", r.measured_parameter, r.apparent_parameter,
          100 * r.parameter_error]],
        caption="simulated parameter: the bench formula on the simulated mean (the lab's convention); "
                f"mean of per-repeat apparent values {r.apparent_parameter_mean:.4g}",
    ))
    emit_json(json_path, r.to_json())


def _partner_rows(r: Any, scale: float, shown: str) -> list:
    # pp-restitution: the second landing Z2 beside Z1 (the formula needs both)
    p = r.partner
    if not p:
        return []
    return [[f"{p['observable']} ({shown})", p["measured"] * scale, p["simulated"] * scale, 100 * p["relative_error"]]]


def _run(test: str, csv: Path, options: dict[str, Any], json_path: Optional[Path], update: Optional[Path],
         drop_bad_rows: bool) -> None:
    r = api.calibrate_bench(test, csv, options, drop_bad_rows=drop_bad_rows, update=update)
    rows = []
    for name, e in r.parameters.items():
        ci = list(e.ci95_or_none) if e.ci95_or_none else None  # one repeat: no SD, no CI
        rows.append([name, e.value, e.mean, e.sd if ci else None, ci, e.min, e.max, e.n, e.unit])
    console.print(table(
        f"{r.test.title}: {csv}",
        ["parameter", "value", "mean", "SD", "95 % CI", "min", "max", "n", "unit"],
        rows,
        caption="value: the formula on the mean of the repeats' inputs (the lab's convention); "
                "mean, SD, CI (t-based), min, max: over the per-repeat values",
    ))
    for n in r.notes:
        note(n)
    for c in r.checks:
        err_console.print(f"[bold yellow]check:[/bold yellow] {escape(c)}", soft_wrap=True)
    if r.materials_path is not None:
        for key, param in r.targets.items():
            console.print(f"materials {r.materials_path}: {key} <- {param} = {r.parameters[param].value:.6g}")
        for ch in r.materials_changes:
            console.print(f"  changed {ch}")
    emit_json(json_path, r.to_json())


def _bench_or_simulate(test: str, csv: Path, opts: dict, json_path, update, drop_bad_rows: bool, simulate,
                       materials, repeats: int, seed: int, sim_out, sets, inverse: bool, tolerance: float) -> None:
    """The bench calibration, then optionally its simulation check or (particle-steel tests) its inverse."""
    if inverse and simulate is None:
        raise InputError("--inverse needs --simulate CLUMP_OR_POPULATION (the pieces to simulate)")
    if simulate is not None and inverse:
        _inverse(test, csv, simulate, materials, repeats, seed, sim_out, sets, opts, tolerance, update, json_path)
        return
    if simulate is not None:
        _run(test, csv, opts, None, update, drop_bad_rows)
        _simulate(test, csv, simulate, materials, repeats, seed, sim_out, sets, opts, json_path)
        return
    _run(test, csv, opts, json_path, update, drop_bad_rows)


@calibrate_app.command("compression")
def compression(csv: Path = _CSV, json_path: Optional[Path] = _JSON, update: Optional[Path] = _UPDATE,
                drop_bad_rows: bool = _DROP) -> None:
    """Poisson's ratio, Young's and shear modulus from the compression test of cylindrical specimens."""
    _run("compression", csv, {}, json_path, update, drop_bad_rows)


@calibrate_app.command("restitution")
def restitution(csv: Path = _CSV, json_path: Optional[Path] = _JSON, update: Optional[Path] = _UPDATE,
                drop_bad_rows: bool = _DROP, simulate: Optional[Path] = _SIM, materials: Optional[Path] = _MATS,
                repeats: int = _REPEATS, seed: int = _SEED, sim_out: Optional[Path] = _SIM_OUT,
                sets: Optional[list[str]] = _SET, inverse: bool = _INV, tolerance: float = _TOL) -> None:
    """Particle-steel restitution e = sqrt(h_r / h_d) from free-fall drops."""
    _bench_or_simulate("restitution", csv, {}, json_path, update, drop_bad_rows, simulate, materials, repeats, seed,
                       sim_out, sets, inverse, tolerance)


@calibrate_app.command("sliding")
def sliding(csv: Path = _CSV, json_path: Optional[Path] = _JSON, update: Optional[Path] = _UPDATE,
            drop_bad_rows: bool = _DROP, simulate: Optional[Path] = _SIM, materials: Optional[Path] = _MATS,
            repeats: int = _REPEATS, seed: int = _SEED, sim_out: Optional[Path] = _SIM_OUT,
            sets: Optional[list[str]] = _SET, inverse: bool = _INV, tolerance: float = _TOL) -> None:
    """Particle-steel sliding friction tan(alpha) from the tilting plate."""
    _bench_or_simulate("sliding", csv, {}, json_path, update, drop_bad_rows, simulate, materials, repeats, seed,
                       sim_out, sets, inverse, tolerance)


@calibrate_app.command("rolling")
def rolling(
    csv: Path = _CSV,
    formula: str = typer.Option("lab", "--formula", help="Which formula is written to materials: 'lab' (the "
                                "lab's, reproduces the published figures) or 'energy' (energy balance)."),
    json_path: Optional[Path] = _JSON, update: Optional[Path] = _UPDATE, drop_bad_rows: bool = _DROP,
    simulate: Optional[Path] = _SIM, materials: Optional[Path] = _MATS, repeats: int = _REPEATS, seed: int = _SEED,
    sim_out: Optional[Path] = _SIM_OUT, sets: Optional[list[str]] = _SET, inverse: bool = _INV,
    tolerance: float = _TOL,
) -> None:
    """Particle-steel rolling friction from the incline-then-flat test (both formulas reported)."""
    _bench_or_simulate("rolling", csv, {"formula": formula}, json_path, update, drop_bad_rows, simulate, materials,
                       repeats, seed, sim_out, sets, inverse, tolerance)


@calibrate_app.command("pp-restitution")
def pp_restitution(
    csv: Path = _CSV,
    drop_height_mm: float = typer.Option(200.0, "--drop-height-mm", help="Drop height K above each impact point."),
    h1_mm: float = typer.Option(200.0, "--h1-mm", help="Height H1 of the first impact point above the floor."),
    h2_mm: float = typer.Option(500.0, "--h2-mm", help="Height H2 of the second impact point above the floor."),
    json_path: Optional[Path] = _JSON, update: Optional[Path] = _UPDATE, drop_bad_rows: bool = _DROP,
    simulate: Optional[Path] = _SIM, materials: Optional[Path] = _MATS, repeats: int = _REPEATS, seed: int = _SEED,
    sim_out: Optional[Path] = _SIM_OUT, sets: Optional[list[str]] = _SET,
) -> None:
    """Particle-particle restitution from the two-incline landings (min/max give the design range)."""
    _bench_or_simulate("pp-restitution", csv, {"drop_height_mm": drop_height_mm, "h1_mm": h1_mm, "h2_mm": h2_mm},
                       json_path, update, drop_bad_rows, simulate, materials, repeats, seed, sim_out, sets, False,
                       0.25)


@calibrate_app.command("pp-sliding")
def pp_sliding(csv: Path = _CSV, json_path: Optional[Path] = _JSON, update: Optional[Path] = _UPDATE,
               drop_bad_rows: bool = _DROP, simulate: Optional[Path] = _SIM, materials: Optional[Path] = _MATS,
               repeats: int = _REPEATS, seed: int = _SEED, sim_out: Optional[Path] = _SIM_OUT,
               sets: Optional[list[str]] = _SET) -> None:
    """Particle-particle sliding friction tan(alpha) on a ginger surface."""
    _bench_or_simulate("pp-sliding", csv, {}, json_path, update, drop_bad_rows, simulate, materials, repeats, seed,
                       sim_out, sets, False, 0.25)


@calibrate_app.command("pp-rolling")
def pp_rolling(
    csv: Path = _CSV,
    release_height_mm: float = typer.Option(200.0, "--release-height-mm", help="Release height D on the incline."),
    plate_height_mm: float = typer.Option(300.0, "--plate-height-mm",
                                          help="Height Q of the plate end above the floor (lab: not stated)."),
    json_path: Optional[Path] = _JSON, update: Optional[Path] = _UPDATE, drop_bad_rows: bool = _DROP,
    simulate: Optional[Path] = _SIM, materials: Optional[Path] = _MATS, repeats: int = _REPEATS, seed: int = _SEED,
    sim_out: Optional[Path] = _SIM_OUT, sets: Optional[list[str]] = _SET,
) -> None:
    """Particle-particle rolling friction, corrected formula 1 - Z3^2 / (2 D (Q - Z3))."""
    _bench_or_simulate("pp-rolling", csv, {"release_height_mm": release_height_mm, "plate_height_mm": plate_height_mm},
                       json_path, update, drop_bad_rows, simulate, materials, repeats, seed, sim_out, sets, False,
                       0.25)


def register(app: typer.Typer) -> None:
    app.add_typer(calibrate_app, name="calibrate")
