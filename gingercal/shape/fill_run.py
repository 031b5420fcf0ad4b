"""One ``gingercal fill`` run: resolve inputs and density, fill, write the clump or population, preview and Pareto files."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from gingercal.errors import InputError
from gingercal.io.atomic import write_json
from gingercal.io.clump import write_clump, write_population
from gingercal.io.materials import default_materials, read_materials
from gingercal.io.mesh import load_mesh
from gingercal.io.provenance import provenance
from gingercal.shape.fill import FillOptions, FillResult, expand_inputs, fill_loaded, fill_population, pareto, pareto_png
from gingercal.shape.preview import preview_png


@dataclass
class FillRun:
    """What a fill run produced.

    Attributes
    ----------
    results : list of FillResult
        One per mesh filled.
    population : bool
        Whether a population file was written.
    output : Path
    density : float, kg/m^3
    density_source : str
    failures : list of str
    pareto_rows : list of dict
    written : list of Path
        Every file written.
    size_distribution : dict or None
        The population's size distribution (see :func:`gingercal.io.clump.size_distribution`).
    """

    results: list[FillResult]
    population: bool
    output: Path
    density: float
    density_source: str
    failures: list[str] = field(default_factory=list)
    pareto_rows: list[dict] = field(default_factory=list)
    written: list[Path] = field(default_factory=list)
    size_distribution: dict | None = None

    def to_json(self) -> dict:
        """The ``gingercal.fill_result`` document (``gingercal fill --json``)."""
        return {
            "format": "gingercal.fill_result", "format_version": 1,
            "output": str(self.output), "population": self.population,
            "density": self.density, "density_source": self.density_source,
            "clumps": [{"name": r.clump.name, "mesh": r.clump.mesh, "spheres": r.clump.n_spheres,
                        "method": r.clump.method, "dimensions": r.clump.dimensions,
                        "end_sizes": r.clump.metrics.get("end_sizes"), "mass": r.clump.mass,
                        "metrics": r.clump.metrics} for r in self.results],
            "failures": self.failures, "pareto": self.pareto_rows,
            "written": [str(p) for p in self.written],
            "provenance": self.results[0].clump.provenance if self.results else None,
        }


def resolve_density(density: float | None, materials: str | os.PathLike | None) -> tuple[float, str]:
    """Density (kg/m^3) and where it came from: ``--density``, ``--materials`` or the default material."""
    if density is not None and materials is not None:
        raise InputError("--density and --materials: give one of them, not both")
    if density is not None:
        if not (density > 0):
            raise InputError(f"--density: expected a positive density in kg/m^3, found {density}")
        return float(density), "--density"
    if materials is not None:
        m = read_materials(materials)
        return m.particle.density.value, f"{materials} [particle.density]"
    return default_materials().particle.density.value, "default material (ginger, published figure)"


def fill_run(inputs: str | os.PathLike, output: str | os.PathLike, options: FillOptions = FillOptions(),
             density: float | None = None, materials: str | os.PathLike | None = None, units: str = "mm",
             repair: bool = True, scale_to_length: float | None = None, with_pareto: bool = False,
             preview: str | os.PathLike | None = None,
             progress: Callable[[str], None] | None = None) -> FillRun:
    """Fill one mesh into a clump file, or many (folder or glob) into a population file.

    Parameters
    ----------
    inputs
        A mesh file, a folder of mesh files, or a glob pattern.
    output
        ``*.clump.json`` for one mesh, the population JSON for many.
    with_pareto
        Also compute sphere count vs error (first mesh only) and write
        ``<output stem>.pareto.png`` and ``.pareto.json`` next to the output.
    preview
        PNG path of the three-view preview (first mesh of a population).
    """
    options.check()
    rho, source = resolve_density(density, materials)
    files, many = expand_inputs(inputs)
    out = Path(output)
    run = FillRun(results=[], population=many, output=out, density=rho, density_source=source)
    if many:
        pop, results, failures = fill_population(files, rho, options, units=units, repair=repair,
                                                 scale_to_length=scale_to_length, progress=progress)
        run.results, run.failures = results, failures
        run.size_distribution = pop.size_distribution
        run.written.append(write_population(out, pop))
    else:
        if progress:
            progress(str(files[0]))
        loaded = load_mesh(files[0], units=units, repair=repair, scale_to_length_m=scale_to_length)
        run.results = [fill_loaded(loaded, rho, options)]
        run.written.append(write_clump(out, run.results[0].clump))
    first = run.results[0]
    if preview is not None:
        c = first.clump
        run.written.append(preview_png(first.body_mesh, c.centres, c.radii, preview,
                                       title=f"{c.name}: {c.n_spheres} spheres ({c.method['name']}), "
                                             f"symmetric mean deviation "
                                             f"{1e3 * c.metrics['symmetric_mean_deviation']:.2f} mm"))
    if with_pareto:
        rows = pareto(first.loaded, rho, options, progress=progress)
        run.pareto_rows = rows
        stem = out.name.split(".")[0]
        png = out.with_name(f"{stem}.pareto.png")
        run.written.append(pareto_png(rows, png, title=f"{first.clump.name}: sphere count vs shape error"))
        pj = out.with_name(f"{stem}.pareto.json")
        write_json(pj, {"format": "gingercal.fill_pareto", "format_version": 1, "rows": rows,
                        "units": "lengths in m, volume error in %, time in s",
                        "provenance": provenance("fill --pareto",
                                                 inputs={"mesh": first.loaded.path} if first.loaded.path else {},
                                                 parameters={"density": rho})})
        run.written.append(pj)
    return run
