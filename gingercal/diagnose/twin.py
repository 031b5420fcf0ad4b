"""Twin experiments: a synthetic bench made by the engine with an effect switched on at a hidden strength.

``make_twin`` simulates every observation of a template study with the effect on (or none: a null
twin; or a mechanism outside the library: an out-of-library twin), with the bench's number of
repeats and a seed of its own, adds measurement noise of a stated magnitude, and writes the study (the
"bench" data a diagnosis sees) and, separately, the answer key.  The diagnosis then runs blind on the
study with the baseline model, which lacks the effect.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gingercal.diagnose.effects import LIBRARY
from gingercal.diagnose.model import Evaluator, ModelSpec, Point, calibrated_theta
from gingercal.diagnose.study import Measured, Study, read_study, write_study
from gingercal.errors import InputError
from gingercal.io.atomic import write_json

ANSWER_FORMAT = "gingercal.twin_answer"

#: Mechanisms the library does not contain, made by other switches of the engine (out-of-library twins).
OUTSIDE: dict[str, tuple[str, dict]] = {
    "rolling_convention": ("the LIGGGHTS constant-torque rolling law (relative angular velocity, reduced radius) "
                           "in place of the commercial one: a contact-law change outside the library",
                           {"rolling_model": "cdt_liggghts"}),
    "no_tension": ("the normal force clipped at zero near separation (no viscous 'tension'): a contact-law change "
                   "outside the library", {"clip_tension": True}),
}

#: Offset between the twin bench's seed and the study's simulation seed (independent orientations).
BENCH_SEED_OFFSET = 1_000_003


def twin_effects() -> list[str]:
    """Names ``make_twin`` accepts: the library's effects, the out-of-library mechanisms, and ``none``."""
    return ["none", *LIBRARY, *OUTSIDE]


def make_twin(template: Study | str | os.PathLike, out: str | os.PathLike, effect: str = "none",
              strength: float | None = None, seed: int = 0, repeats: int = 30, noise: float | None = None,
              cache: str | os.PathLike | None = None, scheduler: str | None = None, cluster: str | None = None,
              workers: int | None = None, progress: Callable | None = None) -> dict[str, Any]:
    """Write ``out/study.toml`` (the synthetic bench) and ``out/answer.json`` (what was withheld).

    Parameters
    ----------
    template : Study or path
        The observations (scenes, options, roles) and the model; its measured data set the noise scale.
    effect : str
        A library effect, an out-of-library mechanism (``OUTSIDE``) or ``"none"`` (a null twin).
    strength : float
        The effect's parameter value (required for library effects; ignored otherwise).
    seed : int
        The twin's seed: the bench repeats use ``seed + 1000003`` as scene seed and the noise draws
        ``default_rng([seed, 17, i])``; the study keeps the template's simulation seed.
    repeats : int
        Bench repeats per observation (the lab's 30).
    noise : float or None
        Measurement noise SD as a fraction of each observation's simulated mean; None: the relative spread
        (SD / |mean|) of the template's measured data for that observation (the sample bench's spread).
    """
    if not isinstance(template, Study):
        template = read_study(template)
    if effect not in twin_effects():
        raise InputError(f"twin: unknown effect {effect!r}; choose one of {', '.join(twin_effects())}")
    if not (isinstance(repeats, int) and repeats >= 3):
        raise InputError(f"twin: repeats must be an integer >= 3, found {repeats!r}")
    if noise is not None and not (math.isfinite(noise) and noise >= 0):
        raise InputError(f"twin: --noise must be a fraction >= 0, found {noise}")
    out = Path(out)
    theta = calibrated_theta(template)
    th0 = tuple(sorted(theta.items()))
    engine = dict(template.engine)
    story = "none: the baseline model itself (a null twin)"
    if effect in LIBRARY:
        e = LIBRARY[effect]
        if strength is None or not math.isfinite(strength) or not (e.lower <= strength <= e.upper):
            raise InputError(f"twin: effect {effect} needs --strength in [{e.lower}, {e.upper}] ({e.parameter}, {e.unit})")
        point = Point("truth", effect, float(strength), th0)
        story = e.story
    else:
        point = Point("truth", None, None, th0)
        if effect in OUTSIDE:
            story, switch = OUTSIDE[effect]
            engine.update(switch)
    truth_study = dataclasses.replace(template, engine=engine)
    cache = Path(cache) if cache is not None else out / "runs"
    spec = ModelSpec.of(truth_study, cache)
    bench_seed = int(seed) + BENCH_SEED_OFFSET
    ev = Evaluator(spec, template.observations, repeats, bench_seed, cache, scheduler, cluster, workers, progress)
    res = ev.run([point])
    obs, key = [], {}
    for i, o in enumerate(template.observations):
        v = res[("truth", o.name)]
        ok = v[np.isfinite(v)]
        if ok.size < 3:
            raise InputError(f"twin: observation {o.name!r} gave only {ok.size} measurable repeats out of {repeats} "
                             "with this effect; change the strength or the scene options")
        mean = float(ok.mean())
        if noise is not None:
            rel = float(noise)
        else:
            rel = o.measured.sd / abs(o.measured.mean) if o.measured.mean != 0 else 0.0
        # a mean of zero (a piece that never rebounds) still gets the bench's noise, on the bench's scale
        sd = rel * (abs(mean) if mean != 0 else abs(o.measured.mean))
        noisy = v + np.random.default_rng([int(seed), 17, i]).normal(0.0, 1.0, v.shape) * sd
        # the parts that localise within the test (a pile's flanks and halves), where the template's bench has
        # them: the same relative noise, drawn from streams of their own (the observable's noise stays as it was)
        parts = {}
        for j, (k, pv) in enumerate(sorted(ev.parts.get(("truth", o.name), {}).items())):
            if k in o.measured.parts:
                pm = float(np.nanmean(pv)) if np.isfinite(pv).any() else 0.0
                parts[k] = pv + np.random.default_rng([int(seed), 17, i, j + 1]).normal(0.0, 1.0, pv.shape) * rel * abs(pm)
        m = Measured.from_values(noisy, f"twin of {o.name}", noise_sd=sd, parts=parts)
        obs.append(dataclasses.replace(o, measured=m))
        key[o.name] = {"clean_mean": mean, "clean_sd": float(ok.std(ddof=1)), "noise_sd": sd,
                       "noisy_mean": m.mean, "n": m.n}
    study = dataclasses.replace(template, title=f"twin: {effect}" + (f" = {strength:g}" if effect in LIBRARY else "")
                                + f", seed {seed}", observations=tuple(obs))
    study_path = write_study(out / "study.toml", study)
    answer = {"format": ANSWER_FORMAT, "format_version": 1, "effect": effect, "strength": strength if effect in LIBRARY
              else None, "in_library": effect in LIBRARY, "story": story, "seed": seed, "bench_seed": bench_seed,
              "repeats": repeats, "noise": "template bench spread" if noise is None else noise,
              "engine_switch": OUTSIDE[effect][1] if effect in OUTSIDE else {}, "observations": key,
              "calibrated": theta}
    write_json(out / "answer.json", answer)
    return {"study": study_path, "answer": out / "answer.json", "answer_key": answer,
            "simulations": ev.simulations, "wall_s": ev.wall_s}


__all__ = ["OUTSIDE", "make_twin", "twin_effects"]
