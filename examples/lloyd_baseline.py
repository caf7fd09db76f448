"""The classical baseline against the paper: Lloyd's algorithm (Cortés et al. 2004), blind and
through the paper's QP as a filter, beside the guarded controller, all scored by the testbed.

Kinematic, 2 s of guarded-fast each: seconds. The table is what a longer
ensemble measures (docs/generalisation.md): what communication-awareness costs in coverage and
buys in the routing constraint. Lloyd routes nothing: its c_i are those of the testbed's routing
reference, the best any routing could do at its positions; the others' are those of their own
routes.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from covcomm.run import run_scenario
from covcomm.scenario import apply_overrides, load_scenario

CONTROLLERS = ("lloyd", "lloyd-filtered", "guarded")

if __name__ == "__main__":
    print(f"{'controller':<16}{'H/∫φ':>8}{'max violation':>15}{'min sep / 2ρ':>14}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in CONTROLLERS:
            scenario = apply_overrides(
                load_scenario("guarded-fast"), [f"controller={name}", "trace.enabled=false"]
            )
            s = run_scenario(
                scenario, world="kinematic", out_dir=Path(tmp) / name, duration_s=2.0,
                figures=False,
            ).summary  # fmt: skip
            sep = s["safety"]["min_point_separation_m"] / s["safety"]["two_rho_m"]
            viol = s["communication"]["max_violation_after_transient"]
            print(f"{name:<16}{s['coverage']['final_ratio']:>8.4f}{viol:>15.3g}{sep:>14.4f}")
