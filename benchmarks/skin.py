"""gingercal's stepping time on the peers' scenes S2 and S3 against the Verlet skin, measured in one process.

The skin does not change the physics: it decides how often the neighbour lists are rebuilt and how many pairs
that do not touch they hold. This script sets up one simulation a skin and steps them in alternated chunks
(S2: the whole schedule of settling, lift and settling to 4 s; S3: 0.5 s), so the machine's slow and fast spells
fall on every skin alike, and prints each skin's time per sphere-step, its rebuilds and its time against the
first skin (whole run, and the median of the ratios of chunks paired by their order: on S2 the lift phase's
length depends on each pile's height, so pairs can be a chunk apart after it; quote the whole-run ratio). Repeat
a skin in the list for an A/A control.
The runs part after a while by round-off (the lists' order changes the order of sums), as any renumbering does.

Run:  .venv/bin/python benchmarks/skin.py [--scene s3] [--skins 0.002 0.004 0.002] [--chunk 300] [--n 2000]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import peers  # noqa: E402  (the scenes, as benchmarks/peers.py sets them up)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=["s2", "s3"], default="s3")
    ap.add_argument("--skins", type=float, nargs="+", default=[0.002, 0.003, 0.004, 0.005, 0.002],
                    help="Verlet skins, m (repeat one for an A/A control)")
    ap.add_argument("--chunk", type=int, default=300, help="steps a simulation runs before the next one's turn")
    ap.add_argument("--n", type=int, default=2000, help="S2 spheres")
    ap.add_argument("--seed", type=int, default=12345, help="S2 packing seed")
    ap.add_argument("--rolling", default="cdt_liggghts")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if any(s <= 0 for s in args.skins) or args.chunk < 1:
        ap.error("skins must be positive and --chunk at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        sims, runs = [], []
        for skin in args.skins:
            if args.scene == "s2":
                sim, meta, _ = peers.s2_simulation(args.n, args.seed, args.rolling, Path(tmp), skin=skin)
                sim.run(1)
                runs.append(peers.s2_schedule(sim, meta, chunk=args.chunk))
            else:
                sim = peers.s3_simulation(args.rolling, skin=skin)
                sim.run(1)
                runs.append(peers.run_chunks(sim, int(math.ceil(0.5 / sim.dt)), args.chunk))
            sims.append(sim)
        chunks: list[list[float]] = [[] for _ in sims]
        alive = list(range(len(sims)))
        while alive:
            for i in list(alive):
                t0 = time.perf_counter()
                try:
                    next(runs[i])
                except StopIteration:
                    alive.remove(i)
                    continue
                chunks[i].append(time.perf_counter() - t0)
    rows = []
    base = sum(chunks[0])
    print(f"{args.scene.upper()}, {args.rolling}, chunks of {args.chunk} steps, alternated in one process")
    for skin, sim, ch in zip(args.skins, sims, chunks):
        spheres = sim.a["sr"].shape[0]
        per = sum(ch) / ((sim.step - 1) * spheres)
        k = min(len(ch), len(chunks[0]))
        ratio_chunks = statistics.median(a / b for a, b in zip(ch[:k], chunks[0][:k]))
        rows.append({"skin_m": skin, "per_sphere_step_s": per, "rebuilds": sim.rebuilds, "steps": sim.step - 1,
                     "vs_first": sum(ch) / base, "vs_first_chunk_median": ratio_chunks})
        print(f"skin {skin * 1e3:g} mm: {per:.3e} s/sphere-step, {sim.rebuilds} rebuilds in {sim.step - 1} steps, "
              f"{sum(ch) / base:.3f} x the first skin's time (per-chunk median {ratio_chunks:.3f})", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"scene": args.scene, "rolling_model": args.rolling, "chunk": args.chunk,
                                         "rows": rows,
                                         "provenance": peers.provenance_record("benchmarks/skin.py", args)},
                                        indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
