"""Geometry (voronoi + safe_cells) and coverage (evaluate) on realistic states.

Run ``python benchmarks/bench_geometry.py`` (``--quick`` for a smoke run). Writes
``benchmarks/results/geometry.json``.

States: N = 14, the positions of a recorded kinematic ``guarded-slow`` run (3 s, 100 states
evenly spaced); N = 1000, the scaled paper family of `common.scaled_scenario` (arena side
2·sqrt(N/14) m, one AP per 7 robots, ring start), a recorded 0.3 s run (30 states). Each call
is timed alone; medians over all (state, round) samples. "before" is the same on the modules
of revision `common.BASELINE`.

The crossover table times, on random positions in the paper arena, the direct
candidate-vertex partition against the Qhull one used above `covcomm.geometry._DIRECT_MAX`
(mirror selection + Delaunay), for N around that size, up to which `voronoi` uses the direct
path.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (  # noqa: E402
    BASELINE,
    baseline_modules,
    median_time,
    record_states,
    scaled_scenario,
    write_json,
)

import covcomm.geometry as geometry  # noqa: E402
from covcomm.arena import Arena  # noqa: E402


def time_calls(positions, net, mods, rounds: int) -> dict[str, float]:
    """Median seconds of voronoi, safe_cells, evaluate and of the three in a row."""
    vor, safe = mods["geometry"].voronoi, mods["geometry"].safe_cells
    ev = mods["coverage"].evaluate
    arena, rho = net.arena, net.motion.safety_margin_m
    clock = time.perf_counter
    samples: dict[str, list[float]] = {"voronoi": [], "safe_cells": [], "evaluate": [], "all": []}
    for x in positions[:2]:  # warm-up
        ev(vor(x, arena), net.density, net.sensing)
    for _ in range(rounds):
        for x in positions:
            t0 = clock()
            tess = vor(x, arena)
            t1 = clock()
            safe(tess, arena, rho)
            t2 = clock()
            ev(tess, net.density, net.sensing)
            t3 = clock()
            samples["voronoi"].append(t1 - t0)
            samples["safe_cells"].append(t2 - t1)
            samples["evaluate"].append(t3 - t2)
            samples["all"].append(t3 - t0)
    return {k: float(np.median(v)) for k, v in samples.items()}


def crossover(sizes, repeat: int) -> list[dict[str, float]]:
    arena = Arena.square(2.0)
    rng = np.random.default_rng(0)
    rows = []
    for n in sizes:
        xs = [rng.uniform(0.05, 1.95, (n, 2)) for _ in range(5)]
        direct = np.median(
            [median_time(lambda x=x: geometry._direct(x, arena), repeat=repeat) for x in xs]
        )
        qhull = np.median(
            [
                median_time(
                    lambda x=x: geometry._build(x, arena, geometry._mirror_selection(x, arena)),
                    repeat=repeat,
                )
                for x in xs
            ]
        )
        rows.append({"n": n, "direct_s": float(direct), "qhull_s": float(qhull)})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    rounds = 1 if args.quick else 10
    current = {"geometry": geometry, "coverage": sys.modules["covcomm.coverage"]}
    before = baseline_modules()
    out = {"baseline_revision": BASELINE, "cases": {}}
    cases = [
        (
            "N=14 guarded-slow",
            "guarded-slow",
            0.5 if args.quick else 3.0,
            20 if args.quick else 100,
        ),
        ("N=1000 scaled family", scaled_scenario(1000), 0.05 if args.quick else 0.3, 30),
    ]
    for label, scenario, duration, count in cases:
        rec = record_states(scenario, duration)
        idx = np.unique(np.linspace(0, len(rec) - 1, count).round().astype(int))
        positions = [rec.positions[k] for k in idx]
        r_big = max(1, rounds // (5 if rec.scenario.n_robots > 100 else 1))
        row = {
            "n_robots": rec.scenario.n_robots,
            "states": len(positions),
            "current": time_calls(positions, rec.network, current, r_big),
            "before": time_calls(positions, rec.network, before, max(1, r_big // 2)),
        }
        out["cases"][label] = row
        print(f"\n{label}: {row['states']} states (median, ms)")
        print(f"  {'call':12s} {'before':>9s} {'current':>9s}")
        for k in ("voronoi", "safe_cells", "evaluate", "all"):
            print(f"  {k:12s} {1e3 * row['before'][k]:9.3f} {1e3 * row['current'][k]:9.3f}")
    sizes = [8, 14, 20, 24, 28, 32, 36, 40, 48] if not args.quick else [14, 32]
    out["crossover"] = crossover(sizes, repeat=5 if args.quick else 30)
    out["direct_max"] = geometry._DIRECT_MAX
    print(
        f"\ndirect vs Qhull partition, random positions (median, µs); _DIRECT_MAX = "
        f"{geometry._DIRECT_MAX}"
    )
    for r in out["crossover"]:
        d, q = 1e6 * r["direct_s"], 1e6 * r["qhull_s"]
        print(f"  N = {r['n']:3d}: direct {d:7.1f}   qhull {q:7.1f}")
    print(f"\nwrote {write_json('geometry', out)}")


if __name__ == "__main__":
    main()
