"""RSM-quadratic vs Gaussian-process surrogates on known test functions with noise, on the same designs.

For each test function (a non-quadratic response and, as a control, a true quadratic), each design
(Box–Behnken, face-centred central composite, Latin hypercube; same sizes for every method) and each of
``--seeds`` noise draws, it fits the quadratic response surface (``optimise fit --model quadratic``) and
the GP kernels of ``optimise fit --method gp``, solves each for the same target and prints, averaged
over the seeds:

- ``rmse``: prediction RMSE against the noise-free truth at 2048 held-out Sobol points in the box;
- ``cover``: solution-set coverage — the fraction of the *true* solution set (the truth's iso-surface
  f = T, sampled by projecting 2048 Sobol points onto it) lying within 0.1 coded units of the predicted set;
- ``prec``: the fraction of the predicted set whose true value is within ``--tol`` of T;
- ``rec_err``: |f(x_rec) − T| at the recommended point;
- ``in_pi``: the fraction of seeds whose noise-free truth at the recommended point lies inside its 95 %
  prediction interval (a new observation's interval includes the noise: an honest model scores ≥ 0.95).

Run: ``.venv/bin/python benchmarks/optimise_gp.py [--seeds 5] [--noise 0.2]`` (a few minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import qmc

from gingercal.doe import designs as D
from gingercal.doe.factors import Factor
from gingercal.doe.fit import fit_results
from gingercal.doe.gp import fit_gp
from gingercal.doe.solve import Goal, _project, solve

NAMES = ("a", "b", "c")


def f_nonquad(x: np.ndarray) -> np.ndarray:
    """A smooth response with saturation and a wave: no quadratic describes it exactly (coded units)."""
    a, b, c = x[:, 0], x[:, 1], x[:, 2]
    return 30.0 + 2.0 * np.tanh(1.8 * a) + 1.2 * np.sin(2.2 * b) + 0.8 * a * c + 0.6 * np.exp(1.2 * c)


def f_quad(x: np.ndarray) -> np.ndarray:
    """A true quadratic (the control: RSM's own model)."""
    a, b, c = x[:, 0], x[:, 1], x[:, 2]
    return 30.0 + 1.5 * a + 1.0 * b + 0.7 * c + 0.5 * a * b - 0.6 * a * a + 0.8 * c * c


class Truth:
    """The noise-free function as a model (predict, numerical gradient) for projecting onto its iso-surface."""

    def __init__(self, f):
        self.f = f

    def predict(self, x):
        return self.f(np.atleast_2d(x))

    def gradient(self, x):
        x = np.atleast_2d(x)
        h = 1e-6
        g = np.zeros_like(x)
        for j in range(x.shape[1]):
            e = np.zeros(x.shape[1]); e[j] = h
            g[:, j] = (self.f(x + e) - self.f(x - e)) / (2 * h)
        return g


def designs() -> dict[str, np.ndarray]:
    fs = [Factor(n, -1.0, 1.0) for n in NAMES]
    return {
        "BBD-15": D.make_design("box-behnken", fs, centre_points=3, randomise=False).coded,
        "CCD-20": D.make_design("central-composite", fs, alpha="face", centre_points=6, randomise=False).coded,
        "LHS-15": D.make_design("latin-hypercube", fs, runs=15, seed=1, randomise=False).coded,
        "LHS-30": D.make_design("latin-hypercube", fs, runs=30, seed=1, randomise=False).coded,
    }


def write_csv(path: Path, x: np.ndarray, y: np.ndarray) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*NAMES, "y"])
        for row, v in zip(x, y):
            w.writerow([*(repr(float(u)) for u in row), repr(float(v))])
    return path


def true_set(f, T: float) -> np.ndarray:
    box = np.tile([-1.0, 1.0], (3, 1))
    sob = qmc.Sobol(d=3, scramble=True, rng=np.random.default_rng(123)).random_base2(11) * 2 - 1
    m = Truth(f)
    p = _project(m, sob, T, box, iters=60)
    return p[np.abs(m.predict(p) - T) < 1e-6]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--noise", type=float, default=0.2, help="noise SD added to every run (response units)")
    ap.add_argument("--tol", type=float, default=0.25, help="|f − T| counted as on the true solution set")
    ap.add_argument("--set-size", type=int, default=512)
    a = ap.parse_args()
    warnings.simplefilter("ignore")
    held = qmc.Sobol(d=3, scramble=True, rng=np.random.default_rng(7)).random_base2(11) * 2 - 1
    methods = ("rsm-quadratic", "gp-matern52", "gp-quadratic+matern52")
    print(f"noise SD {a.noise}, {a.seeds} noise seeds, target T = the truth's median over the box, "
          f"coverage radius 0.1 coded, precision tolerance {a.tol}")
    print(f"{'function':9s} {'design':7s} {'method':22s} {'rmse':>7s} {'cover':>6s} {'prec':>6s} {'rec_err':>8s} "
          f"{'in_pi':>6s} {'fit+solve s':>11s}")
    with tempfile.TemporaryDirectory() as tmp:
        for fname, f in (("nonquad", f_nonquad), ("quad", f_quad)):
            T = float(np.median(f(held)))
            S = true_set(f, T)
            for dname, x in designs().items():
                acc = {m: [] for m in methods}
                for seed in range(a.seeds):
                    rng = np.random.default_rng(1000 + seed)
                    y = f(x) + rng.normal(0, a.noise, len(x))
                    p = write_csv(Path(tmp) / f"{fname}_{dname}_{seed}.csv", x, y)
                    for meth in methods:
                        t0 = time.perf_counter()
                        if meth == "rsm-quadratic":
                            fit = fit_results(p, NAMES, "y", model="quadratic")
                        else:
                            fit = fit_gp(p, NAMES, "y", kernel=meth[3:], seed=seed)
                        s = solve(fit, Goal("target", T), starts=16, seed=seed, set_size=a.set_size)
                        dt = time.perf_counter() - t0
                        m = fit.model("full")
                        rmse = float(np.sqrt(np.mean((m.predict(held) - f(held)) ** 2)))
                        if s["feasible"] and s["solution_set"]:
                            P = np.array(s["solution_set"]["coded"])
                            cover = float(np.mean(cKDTree(P).query(S)[0] <= 0.1))
                            prec = float(np.mean(np.abs(f(P) - T) <= a.tol))
                        else:
                            cover, prec = 0.0, 0.0
                        sol = s["solution"]
                        xr = np.array([[sol["coded"][n] for n in NAMES]])
                        ft = float(f(xr)[0])
                        lo, hi = sol["prediction_interval"]
                        acc[meth].append((rmse, cover, prec, abs(ft - T), float(lo <= ft <= hi), dt))
                for meth in methods:
                    r = np.mean(np.array(acc[meth]), axis=0)
                    print(f"{fname:9s} {dname:7s} {meth:22s} {r[0]:7.3f} {r[1]:6.2f} {r[2]:6.2f} {r[3]:8.3f} "
                          f"{r[4]:6.2f} {r[5]:11.2f}", flush=True)


if __name__ == "__main__":
    main()
