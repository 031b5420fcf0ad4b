"""Bench tests checked and inverted by simulation: the bench value as DEM input, and the input that matches the bench."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from gingercal.dem.settings import EngineSettings
from gingercal.errors import InputError
from gingercal.io.atomic import read_json, write_json
from gingercal.io.clump import read_clump, read_population
from gingercal.io.materials import read_materials
from gingercal.io.provenance import provenance
from gingercal.scenes.base import Progress, options_from_mapping, scene_materials
from gingercal.scenes.runner import SceneRun, get_scene, run_scene


#: Bench test -> (scene, particle-steel property set from the bench value, bench parameter key).
BENCH_SCENES = {
    "restitution": ("drop", "restitution", "restitution"),
    "sliding": ("tilt", "sliding_friction", "sliding_friction"),
    "rolling": ("roll", "rolling_friction", "rolling_friction"),
}

#: The particle-particle bench tests -> (scene, particle-particle property, bench parameter key).  They
#: have ``--simulate`` (a check) but no ``--inverse``: method.md takes the particle-particle values from
#: the angle of repose, the bench giving plausible ranges only.
PP_BENCH_SCENES = {
    "pp-restitution": ("two-incline", "restitution", "restitution"),
    "pp-sliding": ("pp-tilt", "sliding_friction", "sliding_friction"),
    "pp-rolling": ("pp-roll", "rolling_friction", "rolling_friction"),
}


@dataclass(frozen=True)
class BenchSimulation:
    """A bench calibration checked by simulating its test with the bench value as DEM input.

    Attributes
    ----------
    test : str
    calibration : CalibrationResult
    run : SceneRun
    dem_input : dict
        ``{property: value}`` set on the particle-steel pair (the particle-particle pair for the
        ``pp-*`` tests: ``pair``).
    measured, simulated : float
        Bench mean of the observable (SI / deg) and the simulated mean.
    measured_parameter, apparent_parameter : float
        The bench value and the same formula applied to the simulated mean (the lab's convention);
        ``apparent_parameter_mean`` is the mean of the per-repeat apparent values.
    observable_error, parameter_error : float
        Relative errors (simulated − measured) / measured.
    """

    test: str
    calibration: Any
    run: SceneRun
    dem_input: dict
    observable: str
    unit: str
    measured: float
    simulated: float
    simulated_ci95: tuple
    measured_parameter: float
    apparent_parameter: float
    apparent_parameter_mean: float
    observable_error: float
    parameter_error: float
    pair: str = "particle-steel"
    partner: dict | None = None

    def to_json(self) -> dict[str, Any]:
        return {"format": "gingercal.bench_simulation", "format_version": 1, "test": self.test,
                "dem_input": dict(self.dem_input), "dem_input_pair": self.pair, "observable": self.observable,
                "unit": self.unit,
                "measured": self.measured, "simulated": self.simulated, "simulated_ci95": list(self.simulated_ci95),
                "measured_parameter": self.measured_parameter, "apparent_parameter": self.apparent_parameter,
                "apparent_parameter_mean_of_repeats": self.apparent_parameter_mean,
                "observable_relative_error": self.observable_error, "parameter_relative_error": self.parameter_error,
                "partner_observable": self.partner,
                "calibration": self.calibration.to_json(), "simulation": self.run.to_json()}


def _apparent(test: str, value: float, opts: Any, energy: bool = False, run: SceneRun | None = None) -> float:
    # the bench formula applied to one (mean) observable, SI in / dimensionless out
    from gingercal.bench import formulas as F

    if test == "pp-restitution":
        # the lab's e comes from both mean landings (Z1 is the observable compared, Z2 its partner)
        z2 = run.summary["landing_distance_2"].mean if run is not None else math.nan
        return float(F.restitution_two_incline(value, z2, opts.drop_height, opts.impact_height_1,
                                               opts.impact_height_2))
    if test == "pp-sliding":
        return float(F.sliding_friction_tilt(math.radians(value)))
    if test == "pp-rolling":
        return float(F.rolling_friction_plate_exit(value, opts.release_height, opts.plate_height))
    if test == "restitution":
        return float(F.restitution_free_fall(opts.drop_height, value))
    if test == "sliding":
        return float(F.sliding_friction_tilt(math.radians(value)))
    if energy:
        return float(F.rolling_friction_energy(opts.release_height, opts.alpha, value))
    return float(F.rolling_friction_lab(opts.release_height, opts.alpha, value))


@dataclass(frozen=True)
class _Setup:
    # everything a bench simulation needs, read once from the CSV, the pieces and the materials
    test: str
    scene: str
    module: Any
    prop: str
    energy: bool
    cal: Any
    options: Any
    measured: float
    measured_ci95: tuple
    value: float
    pieces: Any
    materials: Any
    partner_measured: float = math.nan


def _prepare(test: str, csv, pieces, materials, bench_options, scene_options,
             particle_particle: bool = False) -> _Setup:
    from gingercal.bench.calibrate import calibrate_bench
    from gingercal.bench.registry import get_test
    from gingercal.bench.stats import t_interval
    from gingercal.io.bench_csv import read_bench_csv

    if test in PP_BENCH_SCENES and not particle_particle:
        raise InputError(f"--inverse: the {test} test has --simulate only; the particle-particle values come from "
                         "the angle of repose (method.md), the bench gives plausible ranges")
    known = BENCH_SCENES | (PP_BENCH_SCENES if particle_particle else {})
    if test not in known:
        raise InputError(f"--simulate / --inverse: the {test} test has no simulated scene; available for "
                         f"{', '.join(known)}")
    scene, prop, param = known[test]
    module, cls = get_scene(scene)
    cal = calibrate_bench(test, csv, bench_options)
    t = get_test(test)
    table = read_bench_csv(csv, t.required, t.optional, what=f"the {test} test")
    table = table.select(table.good_mask())
    col = {k: np.asarray(v, dtype=np.float64) for k, v in table.columns.items() if v.dtype != object}
    opts = dict(scene_options or {})
    if test == "restitution":
        opts.setdefault("drop_height", float(col["drop_height_mm"].mean()) * 1e-3)
        obs = col["rebound_height_mm"] * 1e-3
    elif test in ("sliding", "pp-sliding"):
        obs = col["critical_angle_deg"]
    elif test == "pp-restitution":
        bo = cal.options
        opts.setdefault("drop_height", float(bo["drop_height_mm"]) * 1e-3)
        opts.setdefault("impact_height_1", float(bo["h1_mm"]) * 1e-3)
        opts.setdefault("impact_height_2", float(bo["h2_mm"]) * 1e-3)
        obs = col["z1_mm"] * 1e-3
        partner = float(col["z2_mm"].mean()) * 1e-3
    elif test == "pp-rolling":
        bo = cal.options
        opts.setdefault("release_height", float(bo["release_height_mm"]) * 1e-3)
        opts.setdefault("plate_height", float(bo["plate_height_mm"]) * 1e-3)
        obs = col["z3_mm"] * 1e-3
    else:
        opts.setdefault("release_height", float(col["release_height_mm"].mean()) * 1e-3)
        opts.setdefault("incline_deg", float(col["incline_deg"].mean()))
        obs = col["horizontal_distance_mm"] * 1e-3
    options = options_from_mapping(cls, opts, f"{scene} scene options")
    energy = test == "rolling" and cal.options.get("formula") == "energy"
    if energy:
        param = "rolling_friction_energy"
    piece_path = Path(pieces)
    fmt = read_json(piece_path).get("format")
    loaded = read_clump(piece_path) if fmt == "gingercal.clump" else read_population(piece_path)
    return _Setup(test, scene, module, prop, energy, cal, options, float(obs.mean()), t_interval(obs),
                  cal.parameters[param].value, loaded, read_materials(materials),
                  partner if test == "pp-restitution" else math.nan)


def _run(setup: _Setup, value: float, repeats: int, seed: int, engine, progress, out, prov) -> SceneRun:
    if setup.test in PP_BENCH_SCENES:
        # the bed of fixed pieces is the particle's material: the bench value goes on particle-particle
        from gingercal.scenes.bed import particle_particle_materials

        mats = particle_particle_materials(scene_materials(setup.materials), {setup.prop: value})
    else:
        mats = scene_materials(setup.materials, {setup.prop: value})
    run = run_scene(setup.scene, setup.pieces, mats, setup.options, engine, repeats, seed, progress, out, None, prov)
    if out is not None:
        write_json(Path(out) / "result.json", run.to_json())
    return run


def simulate_bench(test: str, csv: str | os.PathLike, pieces: str | os.PathLike, materials: str | os.PathLike,
                   repeats: int = 10, seed: int = 0, bench_options: Mapping[str, Any] | None = None,
                   scene_options: Mapping[str, Any] | None = None, engine: EngineSettings | None = None,
                   out: str | os.PathLike | None = None, progress: Progress | None = None) -> BenchSimulation:
    """``gingercal calibrate TEST CSV --simulate PIECES``: the bench value as DEM input, the test simulated.

    The scene takes the bench's own geometry from the CSV (drop height; release height and incline)
    and the other inputs from ``materials`` with the particle-steel property of this test replaced by
    the bench value.  Simulated vs measured as the lab reported it: the mean observable and the
    formula on it, each with its relative error.  The ``pp-*`` tests run their scene on a bed of
    fixed pieces with the bench value on the particle-particle pair (the bench's heights K, H1, H2
    or D, Q as the scene's); for ``pp-restitution`` the observable compared is Z1 and the parameter
    is the formula on both mean landings.
    """
    st = _prepare(test, csv, pieces, materials, bench_options, scene_options, particle_particle=True)
    value = st.value
    prov = provenance(f"calibrate {test} --simulate", {"bench_csv": csv, "pieces": pieces, "materials": materials},
                      {"repeats": repeats, "seed": seed, "dem_input": {st.prop: value}})
    run = _run(st, value, repeats, seed, engine, progress, out, prov)
    module = st.module
    summ = run.summary[module.MEASURED]
    sim = summ.mean
    apparent = _apparent(test, sim, st.options, st.energy, run) if math.isfinite(sim) else math.nan
    app_mean = run.summary["apparent_rolling_friction_energy" if st.energy else module.PRIMARY].mean
    partner = None
    if math.isfinite(st.partner_measured):
        z2 = run.summary["landing_distance_2"].mean
        partner = {"observable": "landing_distance_2", "measured": st.partner_measured, "simulated": z2,
                   "relative_error": (z2 - st.partner_measured) / st.partner_measured}
    return BenchSimulation(test, st.cal, run, {st.prop: value}, module.MEASURED, summ.unit, st.measured, sim,
                           summ.ci95, value, apparent, app_mean, (sim - st.measured) / st.measured,
                           (apparent - value) / value,
                           "particle-particle" if test in PP_BENCH_SCENES else "particle-steel", partner)
