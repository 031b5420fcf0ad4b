"""The library entry points, one per pipeline step; the CLI calls these and nothing else.

Everything the ``gingercal`` command can do is callable from Python with the
same arguments.  Library code never prints: it returns values and logs.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

from gingercal.errors import InputError
from gingercal.io.materials import (
    Materials,
    Update,
    default_materials,
    read_materials,
    update_materials,
    write_materials,
)


def materials_init(path: str | os.PathLike, force: bool = False) -> Materials:
    """Write the default ginger/steel materials file (published reference figures) to ``path``.

    Refuses to overwrite an existing file unless ``force``.
    """
    path = Path(path)
    if path.exists() and not force:
        raise InputError(f"{path}: already exists; pass --force to overwrite it")
    m = default_materials()
    write_materials(path, m)
    return m


def materials_show(path: str | os.PathLike) -> Materials:
    """Read and validate a materials file."""
    return read_materials(path)


__all__ = [
    "Materials",
    "Update",
    "materials_init",
    "materials_show",
    "read_materials",
    "update_materials",
]


# Re-exports of the pipeline steps are listed below, one block per step, and imported
# on first use (PEP 562), so that a command imports only what it needs. To add one, add
# its name -> (module, attribute) to _LAZY in its step's block.

_LAZY: dict[str, tuple[str, str]] = {
    # Sample meshes (issue 2, "Samples"): seeded synthetic ginger-like pieces and their size distributions.
    "SPEC_GINGER": ("gingercal.shape.ginger_mesh", "SPEC_GINGER"),
    "DimensionDist": ("gingercal.shape.ginger_mesh", "DimensionDist"),
    "SizeDistribution": ("gingercal.shape.ginger_mesh", "SizeDistribution"),
    "ginger_mesh": ("gingercal.shape.ginger_mesh", "ginger_mesh"),
    "sample_dimensions": ("gingercal.shape.ginger_mesh", "sample_dimensions"),
    "principal_extents": ("gingercal.shape.ginger_mesh", "principal_extents"),
    "make_sample_meshes": ("gingercal.shape.ginger_mesh", "make_population"),
    "read_size_distribution": ("gingercal.shape.ginger_mesh", "read_distribution"),
    # -- bench calibrations and the pipeline (issue 2) ---------------------------------------
    # calibrate_bench(test, csv_path, options, drop_bad_rows=, update=) -> CalibrationResult: one bench test;
    # BENCH_TESTS / get_test: the registry of the seven tests (columns, options, materials keys);
    # read_bench_csv: the strict bench CSV reader; run_pipeline(manifest, out) / read_manifest: the main job.
    "BENCH_TESTS": ("gingercal.bench", "BENCH_TESTS"),
    "BenchTest": ("gingercal.bench", "BenchTest"),
    "CalibrationResult": ("gingercal.bench", "CalibrationResult"),
    "Estimate": ("gingercal.bench", "Estimate"),
    "calibrate_bench": ("gingercal.bench", "calibrate_bench"),
    "get_test": ("gingercal.bench", "get_test"),
    "BenchTable": ("gingercal.io.bench_csv", "BenchTable"),
    "ColumnSpec": ("gingercal.io.bench_csv", "ColumnSpec"),
    "read_bench_csv": ("gingercal.io.bench_csv", "read_bench_csv"),
    "Manifest": ("gingercal.pipeline", "Manifest"),
    "PipelineResult": ("gingercal.pipeline", "PipelineResult"),
    "read_manifest": ("gingercal.pipeline", "read_manifest"),
    "run_pipeline": ("gingercal.pipeline", "run_pipeline"),
    "PipelineError": ("gingercal.pipeline", "PipelineError"),
    "PIPELINE_STEPS": ("gingercal.pipeline", "STEP_NAMES"),
    # --- optimise (designs, response-surface fit with ANOVA, numeric solve) -------------------
    "DesignResult": ("gingercal.doe.commands", "DesignResult"),
    "optimise_design": ("gingercal.doe.commands", "optimise_design"),
    "optimise_fit": ("gingercal.doe.commands", "optimise_fit"),
    "RsmFit": ("gingercal.doe.fit", "RsmFit"),
    "fit_results": ("gingercal.doe.fit", "fit_results"),
    "Goal": ("gingercal.doe.solve", "Goal"),
    "solve_response_surface": ("gingercal.doe.solve", "solve"),
    # --- fill (issue 3): scan mesh -> adaptive multi-sphere clump, measured shape fidelity ----
    # fill(inputs, output, options, density=|materials=, units=, ...) -> FillRun: one mesh -> *.clump.json,
    # a folder/glob -> population file; fill_mesh / fill_loaded: one mesh in memory; pareto: count vs error.
    # Clump / read_clump / write_clump and Population / read_population / write_population: the DEM engine's input.
    "Clump": ("gingercal.io.clump", "Clump"),
    "Population": ("gingercal.io.clump", "Population"),
    "read_clump": ("gingercal.io.clump", "read_clump"),
    "read_population": ("gingercal.io.clump", "read_population"),
    "write_clump": ("gingercal.io.clump", "write_clump"),
    "write_population": ("gingercal.io.clump", "write_population"),
    "LoadedMesh": ("gingercal.io.mesh", "LoadedMesh"),
    "RepairReport": ("gingercal.io.mesh", "RepairReport"),
    "load_mesh": ("gingercal.io.mesh", "load_mesh"),
    "mesh_from_arrays": ("gingercal.io.mesh", "mesh_from_arrays"),
    "FillOptions": ("gingercal.shape.fill", "FillOptions"),
    "FillResult": ("gingercal.shape.fill", "FillResult"),
    "fill_loaded": ("gingercal.shape.fill", "fill_loaded"),
    "fill_mesh": ("gingercal.shape.fill", "fill_mesh"),
    "fill_population": ("gingercal.shape.fill", "fill_population"),
    "pareto": ("gingercal.shape.fill", "pareto"),
    "FillRun": ("gingercal.shape.fill_run", "FillRun"),
    "fill": ("gingercal.shape.fill_run", "fill_run"),
    "MassProperties": ("gingercal.shape.mass", "MassProperties"),
    "mass_properties": ("gingercal.shape.mass", "mass_properties"),
    "clump_metrics": ("gingercal.shape.metrics", "clump_metrics"),
    # --- DEM verification references (issue 4): independent of the engine's kernels ----------
    # integrate_contact(case) -> ContactOutcome: the single-contact ODE oracle of docs/contact-law.md;
    # hertz_elastic / rigid_body_sliding_limits: closed forms; CHUNG_OOI_TESTS / evaluate_chung_ooi_sweep:
    # the eight Chung & Ooi (2011) benchmark tests and the oracle over their sweeps; analytic bench references.
    "Body": ("gingercal.dem.verification.oracles", "Body"),
    "ContactOutcome": ("gingercal.dem.verification.oracles", "ContactOutcome"),
    "ImpactCase": ("gingercal.dem.verification.oracles", "ImpactCase"),
    "hertz_elastic": ("gingercal.dem.verification.oracles", "hertz_elastic"),
    "integrate_contact": ("gingercal.dem.verification.oracles", "integrate_contact"),
    "rigid_body_sliding_limits": ("gingercal.dem.verification.oracles", "rigid_body_sliding_limits"),
    "CHUNG_OOI_TESTS": ("gingercal.dem.verification.chung_ooi", "TESTS"),
    "benchmark_quantities": ("gingercal.dem.verification.chung_ooi", "benchmark_quantities"),
    "impact_cases": ("gingercal.dem.verification.chung_ooi", "impact_cases"),
    "evaluate_chung_ooi_sweep": ("gingercal.dem.verification.chung_ooi", "evaluate_sweep"),
    "block_on_incline_critical_angle": ("gingercal.dem.verification.analytic", "block_on_incline_critical_angle"),
    "intermediate_axis_flip": ("gingercal.dem.verification.analytic", "intermediate_axis_flip"),
    "rayleigh_time_step": ("gingercal.dem.verification.analytic", "rayleigh_time_step"),
    "rolling_sphere_stop": ("gingercal.dem.verification.analytic", "rolling_sphere_stop"),
    "sphere_on_slope_rolls": ("gingercal.dem.verification.analytic", "sphere_on_slope_rolls"),
    # --- Angle of repose from pile photographs (issue 6) -----------------------------------------
    # repose_image(images, options, json_path, csv_path, overlay_dir) -> ReposeBatch: the
    # `gingercal repose-image` step; measure_pile(image array, options) -> PileMeasurement is the same
    # measurement for one image in memory (the simulator's rendered piles use it); synthetic piles
    # with exact ground truth come from gingercal.imaging.synthetic.render(PileSpec).
    "ImageResult": ("gingercal.imaging.batch", "ImageResult"),
    "ReposeBatch": ("gingercal.imaging.batch", "ReposeBatch"),
    "measure_pile": ("gingercal.imaging.measure", "measure_pile"),
    "measure_pile_file": ("gingercal.imaging.measure", "measure_pile_file"),
    "FlankFit": ("gingercal.imaging.options", "FlankFit"),
    "MeasureOptions": ("gingercal.imaging.options", "MeasureOptions"),
    "PileMeasurement": ("gingercal.imaging.options", "PileMeasurement"),
    "repose_image": ("gingercal.imaging.run", "repose_image"),
    "scale_from_reference": ("gingercal.imaging.run", "scale_from_reference"),
    # -- DEM engine (issue 4): the engine, its settings and walls, and its verification suite --------------
    "MaterialTable": ("gingercal.dem.contact_params", "MaterialTable"),
    "PairSpec": ("gingercal.dem.contact_params", "PairSpec"),
    "SolidSpec": ("gingercal.dem.contact_params", "SolidSpec"),
    "EngineSettings": ("gingercal.dem.settings", "EngineSettings"),
    "load_settings": ("gingercal.dem.settings", "load_settings"),
    "Simulation": ("gingercal.dem.simulation", "Simulation"),
    "ClumpTemplate": ("gingercal.dem.state", "ClumpTemplate"),
    "State": ("gingercal.dem.state", "State"),
    "assemble": ("gingercal.dem.state", "assemble"),
    "spheres": ("gingercal.dem.state", "spheres"),
    "BoundedPlane": ("gingercal.dem.walls", "BoundedPlane"),
    "Cylinder": ("gingercal.dem.walls", "Cylinder"),
    "Motion": ("gingercal.dem.walls", "Motion"),
    "Plane": ("gingercal.dem.walls", "Plane"),
    "TriangleMesh": ("gingercal.dem.walls", "TriangleMesh"),
    "validate": ("gingercal.dem.verification.report", "validate"),
    # --- Scene geometry (issue 5, first parts): pile renderer, outline fits, clump insertion ---------------
    # render_spheres(centres, radii, floor_z, options) -> RenderedImage (greyscale front-view photo, px_per_mm);
    # render_views: several azimuths at one scale; write_render_png / read_render_metadata: the PNG and its scale.
    # repose_from_positions(centres, radii, floor_z, azimuths_deg, band) -> ReposeFromPositions: observable (a).
    # insert_clumps(region, templates, count=/fill_height=, fractions, scale, scale_spread, seed) -> InsertionResult.
    "BoxRegion": ("gingercal.scenes.insertion", "BoxRegion"),
    "CylinderRegion": ("gingercal.scenes.insertion", "CylinderRegion"),
    "InsertionResult": ("gingercal.scenes.insertion", "InsertionResult"),
    "insert_clumps": ("gingercal.scenes.insertion", "insert_clumps"),
    "insertion_height": ("gingercal.scenes.insertion", "insertion_height"),
    "packing_fraction": ("gingercal.scenes.insertion", "packing_fraction"),
    "pour_count": ("gingercal.scenes.insertion", "pour_count"),
    "world_spheres": ("gingercal.scenes.insertion", "world_spheres"),
    "PileProfile": ("gingercal.scenes.profile", "PileProfile"),
    "ProfileFlankFit": ("gingercal.scenes.profile", "ProfileFlankFit"),
    "ReposeFromPositions": ("gingercal.scenes.profile", "ReposeFromPositions"),
    "repose_from_positions": ("gingercal.scenes.profile", "repose_from_positions"),
    "surface_profile": ("gingercal.scenes.profile", "surface_profile"),
    "RenderedImage": ("gingercal.scenes.render", "RenderedImage"),
    "RenderOptions": ("gingercal.scenes.render", "RenderOptions"),
    "read_render_metadata": ("gingercal.scenes.render", "read_render_metadata"),
    "render_spheres": ("gingercal.scenes.render", "render_spheres"),
    "render_views": ("gingercal.scenes.render", "render_views"),
    "write_render_png": ("gingercal.scenes.render", "write_render_png"),
    # --- bench scenes as simulations (issue 5): `gingercal simulate`, `calibrate ... --simulate` ------------------
    # simulate(scene, out, materials, clump=|population=, repeats, seed, scene_file, options, overrides) -> SceneRun
    # (writes out/result.json, format gingercal.simulation; finished repeats are reused on a rerun);
    # run_scene(scene, pieces, scene_materials(...), options, engine, repeats, seed): the same in memory;
    # simulate_bench(test, csv, pieces, materials, repeats, seed) -> BenchSimulation: the bench value as DEM input.
    "Piece": ("gingercal.scenes.base", "Piece"),
    "RepeatResult": ("gingercal.scenes.base", "RepeatResult"),
    "SceneMaterials": ("gingercal.scenes.base", "SceneMaterials"),
    "pieces_from": ("gingercal.scenes.base", "pieces_from"),
    "scene_materials": ("gingercal.scenes.base", "scene_materials"),
    "DropOptions": ("gingercal.scenes.drop", "DropOptions"),
    "RollOptions": ("gingercal.scenes.roll", "RollOptions"),
    "BenchSimulation": ("gingercal.scenes.bench_sim", "BenchSimulation"),
    "simulate_bench": ("gingercal.scenes.bench_sim", "simulate_bench"),
    "SCENES": ("gingercal.scenes.runner", "SCENES"),
    "ObservableSummary": ("gingercal.scenes.runner", "ObservableSummary"),
    "SceneRun": ("gingercal.scenes.runner", "SceneRun"),
    "read_scene_file": ("gingercal.scenes.runner", "read_scene_file"),
    "run_scene": ("gingercal.scenes.runner", "run_scene"),
    "simulate": ("gingercal.scenes.runner", "simulate"),
    "TiltOptions": ("gingercal.scenes.tilt", "TiltOptions"),
    # --- inverse calibration by simulation (issue 5): `calibrate restitution|sliding|rolling --inverse` -----------
    # invert_bench(test, csv, pieces, materials, repeats, seed, tolerance, update=) -> InverseResult: the
    # particle-steel input whose simulated observable matches the bench mean (common random numbers, regula falsi).
    "InverseResult": ("gingercal.scenes.inverse", "InverseResult"),
    "invert_bench": ("gingercal.scenes.inverse", "invert_bench"),
    # --- optimise run (issue 7): a design's simulations as a resumable batch ---------------------------------
    # optimise_run(design, out, materials, scene=, clump=|population=, mapping=, replicates=, seed=, flank=, ...)
    # -> OptimiseRun: each row's factor values in a copy of the materials, the scene run through
    # gingercal.doe.batch (atomic per-run results, reruns skip finished runs, retries), responses into the CSV.
    "OPTIMISE_DEFAULT_MAP": ("gingercal.doe.scene_task", "DEFAULT_MAP"),
    "OptimiseRun": ("gingercal.doe.scene_task", "OptimiseRun"),
    "SceneTask": ("gingercal.doe.scene_task", "SceneTask"),
    "optimise_run": ("gingercal.doe.scene_task", "optimise_run"),
    # End sizes (QA): thick-end max and thin-end min radial size of a body-frame mesh (docs/fill.md).
    "end_sizes": ("gingercal.shape.end_sizes", "end_sizes"),
    # Engine extensions (H1): SphereSet(centres, radii, material, motion): a wall body of fixed spheres (a bed of pieces).
    "SphereSet": ("gingercal.dem.walls", "SphereSet"),
    # --- optimise validate / --method gp (issue 7, H2) ----------------------------------------------------------
    # optimise_validate(fit_json, out, materials, clump=|population=, replicates=, points=, ...) -> Validation:
    # the solve's recommended point and a spread of its solution set simulated, vs the 95 % prediction interval.
    "optimise_validate": ("gingercal.doe.validate", "optimise_validate"),
    "Validation": ("gingercal.doe.validate", "Validation"),
    # fit_gp(results, factors, response, levels=, kernel=, seed=) -> GpFit: the GP surrogate `solve` accepts.
    "fit_gp": ("gingercal.doe.gp", "fit_gp"),
    "GpFit": ("gingercal.doe.gp", "GpFit"),
    # --- the generic scene file (issue 5, H4): run_scene("custom", pieces, mats, CustomOptions(walls=..., insert=...,
    # stop=..., output=...)) or simulate("custom", ..., scene_file=...); docs/scene-file.md.
    "CustomOptions": ("gingercal.scenes.custom", "CustomOptions"),
    "draw_profile_overlay": ("gingercal.scenes.render", "draw_profile_overlay"),
    # --- diagnose (issue 8): diagnose(study, out, DiagnoseOptions(...), cache=, scheduler=, ...) -> Diagnosis;
    # make_twin(template, out, effect, strength, seed, repeats, noise) -> paths of the twin study and answer key.
    "diagnose": ("gingercal.diagnose.run", "diagnose"),
    "DiagnoseOptions": ("gingercal.diagnose.run", "DiagnoseOptions"),
    "Diagnosis": ("gingercal.diagnose.run", "Diagnosis"),
    "make_twin": ("gingercal.diagnose.twin", "make_twin"),
    "read_study": ("gingercal.diagnose.study", "read_study"),
    "write_study": ("gingercal.diagnose.study", "write_study"),
    "EFFECT_LIBRARY": ("gingercal.diagnose.effects", "LIBRARY"),
    # --- particle-particle scenes (issue 5, H3): run_scene("two-incline" | "pp-tilt" | "pp-roll", pieces,
    # particle_particle_materials(scene_materials(...), {"restitution": ...}), options); docs/scenes.md.
    "TwoInclineOptions": ("gingercal.scenes.two_incline", "TwoInclineOptions"),
    "PpTiltOptions": ("gingercal.scenes.pp_tilt", "PpTiltOptions"),
    "PpRollOptions": ("gingercal.scenes.pp_roll", "PpRollOptions"),
    "BedOptions": ("gingercal.scenes.bed", "BedOptions"),
    "build_bed": ("gingercal.scenes.bed", "build_bed"),
    "half_piece": ("gingercal.scenes.bed", "half_piece"),
    "particle_particle_materials": ("gingercal.scenes.bed", "particle_particle_materials"),
    # --- optimise search --method gp (issue 7, H6): GP sequential design towards a target
    # optimise_search(out, factors, target, materials, clump=|population=, budget=, tol=, ...) -> SearchResult;
    # sequential_search(task, factors, target, out, ...) drives any batch task (FunctionTask: a Python function).
    "optimise_search": ("gingercal.doe.sequential", "optimise_search"),
    "sequential_search": ("gingercal.doe.sequential", "sequential_search"),
    "FunctionTask": ("gingercal.doe.sequential", "FunctionTask"),
    "SearchResult": ("gingercal.doe.sequential", "SearchResult"),
}


def __getattr__(name: str):
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'gingercal.api' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ += sorted(_LAZY)
