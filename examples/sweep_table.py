"""A sweep and its table: two speeds α, two seeds each, kinematic, half a second a run.

Writes a sweep file (format: docs/sweeps.md), runs it into ``runs/example-sweep`` (running the
script again resumes: finished runs are kept) and reads what it wrote: ``table.md`` (per grid
point, the headline metrics: median [min–max] over the seeds), ``sweep.csv`` (one row per
run) and ``summary.json`` (statistics per grid point). Columns and keys: docs/outputs.md.

    python examples/sweep_table.py
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from covcomm.sweep import run_sweep

SWEEP = """\
scenario = "guarded-fast"
world = "kinematic"
duration_s = 0.5
seeds = 2

[grid]
"motion.speed_mps" = [0.2, 0.5]

[set]
"robots.start_jitter_m" = 0.001
"trace.enabled" = false
"""


def main() -> None:
    root = Path("runs")
    root.mkdir(exist_ok=True)
    sweep_file = root / "example-sweep.toml"
    sweep_file.write_text(SWEEP)
    result = run_sweep(sweep_file, out_dir=root / "example-sweep", workers=1, figures=False)
    print(result.status, result.runs)
    print(result.table)  # table.md

    with open(result.out_dir / "sweep.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            print(f"{row['id']:<22} {row['status']:<9} H/∫φ {float(row['final_ratio']):.4f}")

    summary = json.loads((result.out_dir / "summary.json").read_text())
    for point in summary["points"]:
        stats = point["metrics"]["final_ratio"]
        print(f"{point['grid']}: {point['count']} runs, median H/∫φ {stats['median']:.4f}")
    assert result.status == "complete", result.runs


if __name__ == "__main__":  # the sweep's worker processes import this file: run it once
    main()
