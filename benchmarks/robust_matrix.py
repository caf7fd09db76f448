"""docs/robust.md's families × conditions table: each guarantee as k/n per cell, MuJoCo.

Every built-in scenario family (docs/generalisation.md) under every condition of the verdict —
ideal; latency 30 ms + localisation noise 1 mm; floor friction μ = 0.4; fixed message loss 10 %;
the real e-puck (α = 0.09 m/s) — and, where no target is set, message loss 1 − R(d) and 50 ms of
latency. A cell is a sweep of the family's draws (the same seeds as the family's own sweeps,
``benchmarks/sweeps/robust-family-*-mujoco.toml``) with the condition's keys set, 20 s per run
(runs stop when they converge). The sweep files are written into ``--runs`` (``sweeps/``) and run
with ``covcomm sweep`` (resumable: finished runs are kept):

    python benchmarks/robust_matrix.py --run --runs runs/matrix --write-doc
    python benchmarks/robust_matrix.py --run --controllers guarded --seeds 3 --runs runs/matrix

``--reuse DIR`` takes a family's ideal cell from ``DIR/family-NAME`` (robust_verdict.py's
``--families`` runs, the same sweep) instead of running it again. ``--previous FILE`` keeps the
cells of an earlier result that ``--runs`` has no runs of.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from ensembles import cpu_model, replace_region, run_sweep
from robust_verdict import FAMILIES, GUARANTEES, complete_runs

from covcomm.sweep.spec import toml_value

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
DOC = ROOT / "docs" / "robust.md"

#: Condition → (label, the keys it sets, whether the issue sets a target for it).
CONDITIONS: dict[str, tuple[str, dict[str, Any], bool]] = {
    "ideal": ("ideal", {}, True),
    "latency-noise": (
        "latency 30 ms + noise 1 mm",
        {"actuation.latency_s": 0.03, "localization.noise_std_m": 0.001},
        True,
    ),
    "friction": ("μ = 0.4", {"physics.friction": 0.4}, True),
    "loss": ("fixed loss 10 %", {"comms.loss": "fixed", "comms.loss_probability": 0.1}, True),
    "epuck": (
        "real e-puck, α = 0.09 m/s",
        {"robot.preset": "epuck", "motion.speed_mps": 0.09, "motion.trust_region_m": 0.0009},
        True,
    ),
    "loss-reliability": ("loss 1 − R(d)", {"comms.loss": "reliability"}, False),
    "latency-50": ("latency 50 ms", {"actuation.latency_s": 0.05}, False),
}
CONTROLLERS = ("paper", "guarded", "robust")


def sweep_text(family: str, condition: str, controllers: tuple[str, ...], seeds: int) -> str:
    """The sweep file of one cell."""
    label, keys, _ = CONDITIONS[condition]
    lines = [
        f"# docs/robust.md, families x conditions: family {family!r}, {label}.",
        "# Written by benchmarks/robust_matrix.py; run (resumable) with covcomm sweep.",
        f'family = "{family}"',
        'world = "mujoco"',
        "duration_s = 20.0",
        f"seeds = {seeds}",
        "",
        "[grid]",
        "controller = [" + ", ".join(f'"{c}"' for c in controllers) + "]",
        "",
        "[set]",
        '"trace.enabled" = false',
        *(f'"{k}" = {toml_value(v)}' for k, v in keys.items()),
    ]
    return "\n".join(lines) + "\n"


def cell_dir(runs: Path, family: str, condition: str) -> Path:
    return runs / f"{family}-{condition}"


def run_cells(
    runs: Path,
    families: tuple[str, ...],
    conditions: tuple[str, ...],
    controllers: tuple[str, ...],
    seeds: int,
    reuse: Path | None,
    workers: int = 1,
) -> None:
    """Write and run every cell's sweep (ideal cells found under ``reuse`` are linked)."""
    sweeps = runs / "sweeps"
    sweeps.mkdir(parents=True, exist_ok=True)
    for condition in conditions:
        for family in families:
            out = cell_dir(runs, family, condition)
            if condition == "ideal" and reuse is not None and controllers == ("robust",):
                found = reuse / f"family-{family}"
                if found.is_dir() and not out.exists():
                    out.symlink_to(found.resolve(), target_is_directory=True)
                if out.exists():
                    continue
            path = sweeps / f"{family}-{condition}-mujoco.toml"
            path.write_text(sweep_text(family, condition, controllers, seeds))
            run_sweep(path, out, workers=workers)


def collect(
    runs: Path, families: tuple[str, ...], previous: dict[str, Any] | None
) -> dict[str, dict[str, dict[str, list[dict[str, Any]]]]]:
    """family → condition → controller → runs (from ``runs``, else from ``previous``)."""
    out: dict[str, dict[str, dict[str, list[dict[str, Any]]]]] = {}
    for family in families:
        out[family] = {}
        for condition in CONDITIONS:
            found = complete_runs(cell_dir(runs, family, condition))
            old = ((previous or {}).get(family) or {}).get(condition, {})
            out[family][condition] = {
                c: [r for r in found if r["controller"] == c] or old.get(c, []) for c in CONTROLLERS
            }
    return out


def table(cells: dict[str, dict[str, dict[str, list[dict[str, Any]]]]]) -> str:
    head = ["family", "condition", "controller", "runs", *(label for _, label in GUARANTEES)]
    head += ["all five", "H/∫φ (median)", "H vs guarded"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for family, by_condition in cells.items():
        first = True
        for condition, by in by_condition.items():
            label, _, target = CONDITIONS[condition]
            g = [r["final_ratio"] for r in by.get("guarded", [])]
            g_h = float(np.median(g)) if g else None
            shown = False
            for c in CONTROLLERS:
                runs = by.get(c, [])
                if not runs:
                    continue
                n = len(runs)
                h = float(np.median([r["final_ratio"] for r in runs]))
                row = [family if first else "", "" if shown else label + ("" if target else " ¹")]
                row += [c, str(n)]
                row += [f"{sum(r['holds'][k] for r in runs)}/{n}" for k, _ in GUARANTEES]
                row.append(f"{sum(all(r['holds'].values()) for r in runs)}/{n}")
                row += [f"{h:.4f}", f"{h / g_h:.4f}" if g_h else "—"]
                lines.append("| " + " | ".join(row) + " |")
                first, shown = False, True
    return "\n".join(lines)


def totals(cells: dict[str, dict[str, dict[str, list[dict[str, Any]]]]]) -> dict[str, Any]:
    """Per controller, over the cells with a target: runs, and k per guarantee and all five."""
    out: dict[str, Any] = {}
    for c in CONTROLLERS:
        runs = [
            r
            for by_condition in cells.values()
            for condition, by in by_condition.items()
            if CONDITIONS[condition][2]
            for r in by.get(c, [])
        ]
        if runs:
            out[c] = {
                "runs": len(runs),
                **{k: sum(r["holds"][k] for r in runs) for k, _ in GUARANTEES},
                "all_five": sum(all(r["holds"].values()) for r in runs),
            }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="store_true", help="write and run (or resume) the cells")
    ap.add_argument("--runs", type=Path, default=ROOT / "runs" / "robust-matrix")
    ap.add_argument("--out", type=Path, default=RESULTS / "robust_matrix.json")
    ap.add_argument("--controllers", nargs="+", default=["robust"], choices=CONTROLLERS)
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=list(CONDITIONS))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=1, help="covcomm sweep --workers")
    ap.add_argument("--reuse", type=Path, help="robust_verdict.py --families runs (ideal cells)")
    ap.add_argument("--previous", type=Path, help="an earlier result for cells not run here")
    ap.add_argument("--write-doc", action="store_true", help="update docs/robust.md")
    args = ap.parse_args()
    if args.seeds < 1:
        sys.exit(f"--seeds={args.seeds} must be >= 1")
    families, conditions = tuple(args.families), tuple(args.conditions)
    if args.run:
        run_cells(
            args.runs,
            families,
            conditions,
            tuple(args.controllers),
            args.seeds,
            args.reuse,
            workers=args.workers,
        )
    previous = json.loads(args.previous.read_text())["cells"] if args.previous else None
    cells = collect(args.runs, tuple(FAMILIES), previous)
    text = table(cells)
    print(text)
    result = {
        "command": "python benchmarks/robust_matrix.py --run --write-doc",
        "cpu": cpu_model(),
        "totals": totals(cells),
        "cells": cells,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    if args.write_doc:
        replace_region(DOC, "robust-matrix", text)


if __name__ == "__main__":
    main()
