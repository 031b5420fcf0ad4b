"""Cost of the single-piece scenes, the unit of work of `gingercal diagnose`: wall time per repeat and per step.

Runs every observation of a study (default samples/diagnose/twin.toml, a 20-sphere clump) at its baseline
model, ``--repeats`` repeats each after one warm-up repeat (compilation excluded), and prints seconds per
repeat, steps per repeat and microseconds per step.  The per-step figure of a one-clump scene is dominated
by fixed costs (the kernel call, the scene's per-sample Python); compare it across commits on one machine.

    .venv/bin/python benchmarks/single_piece.py [--study samples/diagnose/twin.toml] [--repeats 4]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gingercal.diagnose import model as M  # noqa: E402
from gingercal.diagnose.study import read_study  # noqa: E402
from gingercal.scenes.runner import run_scene  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, default=ROOT / "samples" / "diagnose" / "twin.toml")
    ap.add_argument("--repeats", type=int, default=4)
    a = ap.parse_args()
    st = read_study(a.study)
    spec = M.ModelSpec.of(st, tempfile.mkdtemp())
    print(f"{'observation':<18} {'scene':<6} {'s/repeat':>9} {'steps':>8} {'us/step':>8}")
    total = 0.0
    for o in st.observations:
        ctx = M.build_context(spec, M.observation_key(o), M.Point("baseline"), a.repeats, 7)
        run_scene(ctx.scene, ctx.pieces, ctx.mats, ctx.options, ctx.engine, 1, 3)  # compile / warm up
        t0 = time.perf_counter()
        run = run_scene(ctx.scene, ctx.pieces, ctx.mats, ctx.options, ctx.engine, a.repeats, 7)
        wall = (time.perf_counter() - t0) / a.repeats
        steps = sum(r.info["steps"] for r in run.repeats) / a.repeats
        total += wall
        print(f"{o.name:<18} {o.scene:<6} {wall:9.3f} {steps:8.0f} {wall / steps * 1e6:8.2f}")
    print(f"{'all':<18} {'':<6} {total:9.3f}   (one repeat of every observation, s)")


if __name__ == "__main__":
    main()
