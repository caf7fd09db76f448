"""docs/robust.md's search for command sequences that break the speed governor's bound.

Mechanism 1 plans at α_plan = α / (1 + κ), κ = 2M / (1 − M) from the largest overshoot M of
the robot model's response to a step turn from steady motion: for a *linear* second-order
response that bounds the point speed over every command sequence by α. The MuJoCo robot is
not linear (its tyres slip, its chassis spins to move its point), so this script looks for
sequences that break it: random command sequences at the planning speed on the scenario's own
robot model (:func:`covcomm.sim.calibration.calibration_world`), each 1.5 s from a random
heading at rest, of three kinds —

- ``walk``: the command's direction a random walk, 5–30° per control period;
- ``jumps``: a held direction that jumps by a uniform angle in (−π, π) with probability
  0.05–0.3 a period;
- ``mixed``: both, 2–15° and 0.02–0.15;

and reports, per condition, the largest point speed over α (at every physics step) and the
share of sequences above α (1 + 1e-3), beside the calibration's own single-turn ratio.

    python benchmarks/governor_search.py --sequences 4200 --write-doc
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from ensembles import cpu_model, replace_region

from covcomm.scenario import apply_overrides, load_scenario
from covcomm.sim.calibration import calibration_world, speed_overshoot
from covcomm.teams.robust import RobustOptions, calibrated_kappa, robust_scenario

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
DOC = ROOT / "docs" / "robust.md"

#: Condition → (label, overrides of robust-fast).
CONDITIONS: dict[str, tuple[str, list[str]]] = {
    "ideal": ("paper-fast, ideal", []),
    "friction": ("paper-fast, μ = 0.4", ["physics.friction=0.4"]),
    "epuck": (
        "real e-puck, α = 0.09 m/s",
        ["robot.preset=epuck", "motion.speed_mps=0.09", "motion.trust_region_m=0.0009"],
    ),
}
KINDS = ("walk", "jumps", "mixed")
STEPS = 150


def directions(kind: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """(STEPS, n) command directions of one batch of sequences, rad."""
    shape = (STEPS, n)
    if kind == "walk":
        return np.cumsum(rng.normal(0, 1, shape) * np.radians(rng.uniform(5, 30, n)), axis=0)
    if kind == "jumps":
        p = rng.uniform(0.05, 0.3, n)
        return np.cumsum((rng.random(shape) < p) * rng.uniform(-np.pi, np.pi, shape), axis=0)
    sig, p = np.radians(rng.uniform(2, 15, n)), rng.uniform(0.02, 0.15, n)
    jumps = (rng.random(shape) < p) * rng.uniform(-np.pi, np.pi, shape)
    return np.cumsum(rng.normal(0, 1, shape) * sig + jumps, axis=0)


def search(condition: str, sequences: int, seed: int) -> dict[str, Any]:
    """One condition's search (module docstring)."""
    label, overrides = CONDITIONS[condition]
    s = robust_scenario(apply_overrides(load_scenario("robust-fast"), overrides))
    alpha, dt, n = s.motion.speed_mps, s.motion.control_period_s, s.n_robots
    kappa = calibrated_kappa(s, alpha, RobustOptions().calibration_speeds)
    plan = alpha / (1.0 + kappa)
    single = speed_overshoot(s, plan).ratio
    world = calibration_world(s)
    side = int(np.ceil(np.sqrt(n)))
    idx = np.arange(n)
    grid = 0.8 * (1.0 + np.c_[idx % side, idx // side]) - [0.4, 0.0]
    rng = np.random.default_rng(seed)
    peaks: dict[str, list[float]] = {k: [] for k in KINDS}
    batches = max(1, int(np.ceil(sequences / n)))
    t0 = time.perf_counter()
    for b in range(batches):
        kind = KINDS[b % len(KINDS)]
        ang = directions(kind, rng, n)
        world.reset(grid, rng.uniform(-np.pi, np.pi, n))
        peak = np.zeros(n)
        for k in range(STEPS):
            u = plan * np.c_[np.cos(ang[k]), np.sin(ang[k])]
            peak = np.maximum(peak, world.advance(u, dt).max_point_speed)
        peaks[kind] += list(peak / alpha)
        print(f"  {condition}: batch {b + 1}/{batches}", file=sys.stderr, flush=True)
    every = np.concatenate([np.asarray(v) for v in peaks.values()])
    return {
        "label": label,
        "alpha_mps": alpha,
        "kappa": kappa,
        "plan_over_alpha": 1.0 / (1.0 + kappa),
        "single_turn_over_alpha": single / (1.0 + kappa),
        "sequences": int(every.size),
        "max_over_alpha": float(every.max()),
        "p99_over_alpha": float(np.percentile(every, 99)),
        "share_above": float(np.mean(every > 1.0 + 1e-3)),
        "by_kind": {
            k: {
                "sequences": len(v),
                "max_over_alpha": float(np.max(v)),
                "share_above": float(np.mean(np.asarray(v) > 1.0 + 1e-3)),
            }
            for k, v in peaks.items()
            if v
        },
        "wall_s": time.perf_counter() - t0,
    }


def table(results: dict[str, dict[str, Any]]) -> str:
    head = [
        "condition",
        "κ",
        "α_plan / α",
        "single turns: max point / α",
        "sequences",
        "max point / α",
        "99th percentile",
        "above α (1 + 1e-3)",
        "walk / jumps / mixed: max",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results.values():
        found = [r["by_kind"].get(k) for k in KINDS]
        kinds = " / ".join("—" if f is None else f"{f['max_over_alpha']:.4f}" for f in found)
        row = [
            r["label"],
            f"{r['kappa']:.3f}",
            f"{r['plan_over_alpha']:.3f}",
            f"{r['single_turn_over_alpha']:.4f}",
            str(r["sequences"]),
            f"{r['max_over_alpha']:.4f}",
            f"{r['p99_over_alpha']:.4f}",
            f"{100 * r['share_above']:.2f} %",
            kinds,
        ]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=list(CONDITIONS))
    ap.add_argument("--sequences", type=int, default=4200, help="per condition")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS / "governor_search.json")
    ap.add_argument("--write-doc", action="store_true", help="update docs/robust.md")
    args = ap.parse_args()
    if args.sequences < 1:
        sys.exit(f"--sequences={args.sequences} must be >= 1")
    results = {c: search(c, args.sequences, args.seed) for c in args.conditions}
    text = table(results)
    print(text)
    out = {
        "command": "python benchmarks/governor_search.py " + " ".join(sys.argv[1:]),
        "cpu": cpu_model(),
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    if args.write_doc:
        replace_region(DOC, "governor-search", text)


if __name__ == "__main__":
    main()
