"""``gingercal fill``: scan mesh(es) -> multi-sphere clump file or shape population, with measured fidelity."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from gingercal import api
from gingercal.cli.console import console, emit_json, err_console, note, table
from gingercal.errors import BatchError


def _mm(v: float | None) -> float | None:
    return None if v is None else 1e3 * v


def fill(
    mesh: str = typer.Argument(..., help="A mesh file (STL, PLY, OBJ, OFF), a folder of them, or a glob."),
    output: Path = typer.Option(..., "-o", "--output", help="Clump file (*.clump.json), or the population file."),
    units: str = typer.Option("mm", "--units", help="Unit of the mesh coordinates: mm or m."),
    method: str = typer.Option("adaptive", "--method", help="adaptive (variable radii) or uniform (equal spheres)."),
    max_spheres: Optional[int] = typer.Option(None, "--max-spheres", help="Adaptive: most spheres (default 60 "
                                              "without a tolerance, 1000 with one)."),
    tolerance_volume: Optional[float] = typer.Option(None, "--tolerance-volume", help="Adaptive: stop once the "
                                                     "union volume is within this many % of the mesh's."),
    tolerance_surface_mm: Optional[float] = typer.Option(None, "--tolerance-surface-mm", help="Adaptive: stop "
                                                         "once the symmetric mean surface deviation is this small."),
    min_radius_mm: float = typer.Option(0.0, "--min-radius-mm", help="Adaptive: smallest sphere radius."),
    max_protrusion_mm: Optional[float] = typer.Option(None, "--max-protrusion-mm", help="Adaptive: farthest a "
                                                      "sphere may reach outside the mesh (default a tenth of (volume/spheres)^(1/3))."),
    radius_mm: float = typer.Option(2.0, "--radius-mm", help="Uniform: sphere radius (the lab used 2 mm)."),
    smoothing: float = typer.Option(0.5, "--smoothing", help="Uniform: overlap ratio in [0, 1); spacing "
                                    "= 2 R (1 - S)."),
    density: Optional[float] = typer.Option(None, "--density", help="Density, kg/m^3."),
    materials: Optional[Path] = typer.Option(None, "--materials", help="Take the density from this materials file."),
    scale_to_length_mm: Optional[float] = typer.Option(None, "--scale-to-length-mm", help="Scale the mesh so that "
                                                       "its longest extent is this (for files of unknown unit)."),
    no_repair: bool = typer.Option(False, "--no-repair", help="Refuse defective meshes instead of repairing them."),
    seed: int = typer.Option(0, "--seed", help="Seed of every random sample."),
    grid_nodes: int = typer.Option(300_000, "--grid-nodes", help="Adaptive: distance-field grid nodes inside the "
                                   "body (resolution; fewer is faster and coarser)."),
    pareto: bool = typer.Option(False, "--pareto", help="Also print and save sphere count vs error "
                                "(<output>.pareto.png/.json)."),
    preview: Optional[Path] = typer.Option(None, "--preview", help="Write a three-view PNG of the clump."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the results as JSON here."),
) -> None:
    """Fill a scanned piece with overlapping spheres; write the clump and its measured shape fidelity."""
    options = api.FillOptions(
        method=method, max_spheres=max_spheres, tolerance_volume_pct=tolerance_volume,
        tolerance_surface=None if tolerance_surface_mm is None else tolerance_surface_mm * 1e-3,
        min_radius=min_radius_mm * 1e-3,
        max_protrusion=None if max_protrusion_mm is None else max_protrusion_mm * 1e-3,
        radius=radius_mm * 1e-3, smoothing=smoothing, seed=seed, grid_nodes=grid_nodes,
    )
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=err_console, transient=True, disable=not err_console.is_terminal) as prog:
        task = prog.add_task("filling", total=None)
        run = api.fill(mesh, output, options, density=density, materials=materials, units=units,
                       repair=not no_repair, scale_to_length=None if scale_to_length_mm is None
                       else scale_to_length_mm * 1e-3, with_pareto=pareto, preview=preview,
                       progress=lambda s: prog.update(task, description=f"filling {s}"))
    note(f"density {run.density:g} kg/m^3 from {run.density_source}")
    for r in run.results:
        for line in r.loaded.repair.items():
            note(f"{r.loaded.name}: repaired: {line}")
    if len(run.results) == 1:
        console.print(_single_table(run.results[0].clump, str(run.output)))
    else:
        rows = []
        for r in run.results:
            c, m = r.clump, r.clump.metrics
            e = m.get("end_sizes") or {}
            # Sizes joined into two cells, one decimal (0.1 mm): twelve numeric columns wrapped
            # and truncated the piece names at 100 columns.
            lwt = "×".join(f"{_mm(v):.1f}" for v in c.dimensions)
            ends = (f"{_mm(e['thick_end_max_radial']):.1f}/{_mm(e['thin_end_min_radial']):.1f}" if e else None)
            rows.append([c.name, c.n_spheres, lwt, ends, round(1e3 * c.mass, 1),
                         round(m["volume_error_pct"]["value"], 2), round(_mm(m["symmetric_mean_deviation"]), 3),
                         round(_mm(m["hausdorff"]), 2), round(c.method.get("time_s"), 1)])
        console.print(table(
            f"Population: {run.output}",
            ["piece", "spheres", "L×W×T mm", "ends mm", "mass g", "vol %", "sym mm", "max mm", "time s"],
            rows, caption="ends: thick-end max / thin-end min radial size (docs/fill.md); vol: union volume "
                          "error; sym: mean of the mesh→clump and clump→mesh mean deviations; max: Hausdorff"))
        d = _distribution_rows(run.size_distribution or {}) + _end_rows(run.results)
        console.print(table("Size distribution of the population",
                            ["quantity", "mean", "SD", "min", "max", "unit"], d))
    for f in run.failures:
        note(f"skipped: {f}")
    if run.pareto_rows:
        console.print(table(
            "Sphere count vs error (adaptive and uniform at the same counts)",
            ["method", "target", "spheres", "vol err %", "symmetric mm", "mesh→clump mm", "clump→mesh mm",
             "max mm", "time s"],
            # rounded to what the error bars support, so that the headers fit 100 columns unclipped
            [[x["method"], x["target"], x["spheres"], round(x["volume_error_pct"], 1),
              round(_mm(x["symmetric_mean_deviation"]), 3), round(_mm(x["mesh_to_clump_mean"]), 3),
              round(_mm(x["clump_to_mesh_mean"]), 3), round(_mm(x["hausdorff"]), 1), round(x["time_s"], 2)]
             for x in run.pareto_rows],
        ))
    for p in run.written:
        err_console.print(f"wrote {p}")
    emit_json(json_path, run.to_json())
    if run.failures:
        raise BatchError(f"{len(run.failures)} of {len(run.failures) + len(run.results)} meshes failed; "
                             f"the others were filled and written to {run.output}")


def _single_table(c, output: str):
    m = c.metrics
    ci = m["volume_error_pct"]["ci95"]
    rows = [
        ["method", c.method["name"], ""],
        ["spheres", c.n_spheres, ""],
        ["radius min / mean / max", f"{_mm(m['radius_min']):.3g} / {_mm(m['radius_mean']):.3g} / "
                                    f"{_mm(m['radius_max']):.3g}", "mm"],
        ["length × width × thickness", f"{_mm(c.dimensions[0]):.4g} × {_mm(c.dimensions[1]):.4g} × "
                                       f"{_mm(c.dimensions[2]):.4g}", "mm"],
        ["thick-end max / thin-end min radial size", _ends(m), "mm"],
        ["mass (from the mesh)", 1e3 * c.mass, "g"],
        ["volume error (union vs mesh)", f"{m['volume_error_pct']['value']:.3g} ± {ci:.2g}", "%"],
        ["union outside the mesh", m["union_outside_mesh_pct"]["value"], "% of mesh volume"],
        ["mesh → clump mean / p95 / max", _triple(m["mesh_to_clump"]), "mm"],
        ["clump → mesh mean / p95 / max", _triple(m["clump_to_mesh"]), "mm"],
        ["symmetric mean deviation", f"{_mm(m['symmetric_mean_deviation']):.4g} ± "
                                     f"{_mm(1.96 * m['symmetric_mean_deviation_se']):.1g}", "mm"],
        ["max protrusion beyond the mesh", _mm(m["max_protrusion"]), "mm"],
        ["inertia error (max of x, y, z)", m["inertia_error_max_pct"], "%"],
        ["bumpiness (RMS / 5–95 % spread)", f"{_mm(m['bumpiness_rms']):.3g} / {_mm(m['bumpiness_p5_p95']):.3g}", "mm"],
        ["time (fill)", c.method.get("time_s"), "s"],
    ]
    if c.method["name"] == "adaptive":
        rows.insert(2, ["stopped by", c.method.get("stopped_by"), ""])
    return table(f"Clump: {output}", ["quantity", "value", "unit"], rows,
                 caption="deviations over area-uniform samples, exact distances; volume by randomised QMC (95 %)")


def _ends(m: dict) -> str:
    e = m.get("end_sizes")
    if not e:
        return "—"
    return f"{_mm(e['thick_end_max_radial']):.4g} / {_mm(e['thin_end_min_radial']):.4g}"


def _triple(d: dict) -> str:
    return f"{_mm(d['mean']):.3g} / {_mm(d['p95']):.3g} / {_mm(d['max']):.3g}"


def _distribution_rows(dist: dict) -> list:
    rows = []
    for key, scale, unit in (("length", 1e3, "mm"), ("width", 1e3, "mm"), ("thickness", 1e3, "mm"),
                             ("mass", 1e3, "g"), ("volume", 1e6, "cm³")):
        if key not in dist:
            continue
        d = dist[key]
        rows.append([key, d["mean"] * scale, d["sd"] * scale, d["min"] * scale, d["max"] * scale, unit])
    return rows


def _end_rows(results) -> list:
    # The population file's size distribution (gingercal.io.clump) has no end sizes; summarise them here.
    rows = []
    for key, label in (("thick_end_max_radial", "thick_end"), ("thin_end_min_radial", "thin_end")):
        v = np.array([1e3 * r.clump.metrics["end_sizes"][key] for r in results
                      if r.clump.metrics.get("end_sizes")])
        if v.size:
            rows.append([label, float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else None,
                         float(v.min()), float(v.max()), "mm"])
    return rows


def register(app: typer.Typer) -> None:
    app.command("fill")(fill)
