"""Read a run directory: the verdict, the time series, the trace.

Runs guarded-fast for 1 s in the kinematic world into ``runs/example-read`` (or reads the run
directory given as the argument), then reads ``summary.json`` (the verdict on the paper's
guarantees), ``timeseries.npz`` (every array, one row per control step) and ``trace.rrd``
(the rerun recording, without a viewer). The keys: docs/outputs.md.

    python examples/read_run.py [RUN_DIR]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import rerun as rr

if len(sys.argv) > 1:
    run_dir = Path(sys.argv[1])
else:
    from covcomm import load_scenario
    from covcomm.run import run_scenario

    result = run_scenario(
        load_scenario("guarded-fast"), world="kinematic", out_dir=Path("runs/example-read"),
        force=True, duration_s=1.0, figures=False,
    )  # fmt: skip
    run_dir = result.out_dir

# summary.json: the verdict, five keys, each {holds, value, limit, margin, unit, says}
summary = json.loads((run_dir / "summary.json").read_text())
for key, entry in summary["verdict"].items():
    print(f"{key:<20} {'yes' if entry['holds'] else 'NO' if entry['holds'] is False else '?':<4}"
          f"{entry['says']}")  # fmt: skip

# timeseries.npz: t (S,), positions (S, N, 2), constraint (S, N), coverage (S,), ...
with np.load(run_dir / "timeseries.npz") as ts:
    t, x, c, h = ts["t"], ts["positions"], ts["constraint"], ts["coverage"]
    phi_mass = float(ts["phi_mass"])
gaps = np.linalg.norm(x[:, :, None] - x[:, None, :], axis=-1)  # (S, N, N) m
gaps[:, np.arange(x.shape[1]), np.arange(x.shape[1])] = np.inf
two_rho = summary["safety"]["two_rho_m"]  # 2ρ, m
print(f"{t.size} steps to t = {t[-1]:.2f} s; H/∫φ {h[0] / phi_mass:.3f} → {h[-1] / phi_mass:.3f}")
print(f"closest points at the t_k: {gaps.min() / two_rho:.3f}·2ρ; lowest c_i {c.min():+.3g}")

# trace.rrd: chunks of one entity each, as pyarrow record batches
if (run_dir / "trace.rrd").is_file():
    points = {}
    for chunk in rr.chunk.RrdReader(run_dir / "trace.rrd").stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/robots/points" and "step" in batch.schema.names:
            steps = batch.column("step").to_pylist()
            xy = batch.column("Points2D:positions").to_pylist()
            points.update(zip(steps, xy, strict=True))
    last = max(points)
    traced = np.asarray(points[last], dtype=float)  # (N, 2) the robots at the last traced step
    print(f"trace: {len(points)} steps of robots/points, the last equal to the time series:",
          np.allclose(traced, x[last], atol=1e-6))  # fmt: skip
