"""Control-step time against team size on the scaled paper family, and its growth exponent.

Run ``python benchmarks/bench_scaling.py`` (``--quick`` for a smoke run). Writes
``benchmarks/results/scaling.json``.

Family (`common.scaled_scenario`, base ``guarded-slow``): arena side 2·sqrt(N/14) m, ceil(N/7)
APs on a grid, the paper density stretched with the arena (means × side/2, covariances ×
side²/4), the paper's l, u, σ, ρ, and the robots started on 7-robot rings of radius 0.2 m
around the APs (routing-feasible: every robot is within l of its AP). For each N a kinematic
run of 1 s (100 control steps) is recorded and `Network.step` is timed on 30 of its states,
evenly spaced (medians over states × rounds, per phase too). The growth exponent is the slope
of the least-squares line through (log N, log median step) for N = 100 … 1000. "before" (the
modules of revision `common.BASELINE`) is timed on 10 of the states, once.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (  # noqa: E402
    BASELINE,
    baseline_modules,
    record_states,
    scaled_scenario,
    time_phases,
    use_modules,
    write_json,
)

SIZES = (14, 50, 100, 200, 500, 1000)
FIT = (100, 1000)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-before", action="store_true", help="skip the baseline modules")
    args = ap.parse_args()
    before = None if args.no_before else baseline_modules()
    rows = []
    for n in SIZES:
        rec = record_states(scaled_scenario(n), 0.1 if args.quick else 1.0)
        inputs = list(rec.subsample(5 if args.quick else 30))
        rounds = 1 if args.quick else (5 if n <= 200 else 2)
        row = {"n": n, "n_access_points": rec.scenario.n_access_points}
        row["current"] = time_phases(rec.network, inputs, rounds=rounds)
        if before is not None:
            undo = use_modules(rec.network, before)
            try:
                row["before"] = time_phases(
                    rec.network, inputs[:: max(1, len(inputs) // 10)], rounds=1
                )
            finally:
                undo()
        rows.append(row)
        b = f"   before {1e3 * row['before']['total']:8.2f} ms" if "before" in row else ""
        ph = "  ".join(f"{k} {1e3 * v:.2f}" for k, v in row["current"].items() if k != "total")
        print(f"N = {n:5d}: step {1e3 * row['current']['total']:8.3f} ms  ({ph}){b}", flush=True)
    fit = [r for r in rows if FIT[0] <= r["n"] <= FIT[1]]
    slope, _ = np.polyfit(
        np.log([r["n"] for r in fit]), np.log([r["current"]["total"] for r in fit]), 1
    )
    out = {
        "family": "scaled guarded-slow (common.scaled_scenario)",
        "baseline_revision": BASELINE,
        "rows": rows,
        "fit_range": FIT,
        "exponent": float(slope),
    }
    if all("before" in r for r in fit):
        slope_b, _ = np.polyfit(
            np.log([r["n"] for r in fit]), np.log([r["before"]["total"] for r in fit]), 1
        )
        out["exponent_before"] = float(slope_b)
    print(f"growth exponent (log-log least squares, N = {FIT[0]}..{FIT[1]}): {slope:.3f}")
    if "exponent_before" in out:
        print(f"before: {out['exponent_before']:.3f}")
    print(f"wrote {write_json('scaling', out)}")


if __name__ == "__main__":
    main()
