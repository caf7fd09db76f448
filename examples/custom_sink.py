"""A sink of your own: how deep inside its safe cell each robot stayed.

A sink sees every step of the loop (``on_step(record)``) and may add keys to the run's summary
(``finish``). This one measures, per robot, the smallest slack of its controlled point inside
its safe cell F_i (each Voronoi edge moved inward by ρ, paper eq. 19–21): ≥ 0 while the point
is where the controller's guarantee needs it. Kinematic world, 2 s, a few seconds to run.

    python examples/custom_sink.py
"""

from __future__ import annotations

import numpy as np

from covcomm import Simulation, load_scenario
from covcomm.loop import SinkBase


class SafeSlack(SinkBase):
    """Smallest ``offset − normal · x_i`` of F_i over the run, per robot, m."""

    name = "safe_slack"

    def start(self, sim):
        self.slack_m = np.full(sim.n_robots, np.inf)

    def on_step(self, record):
        if record.control is None:  # a step the user commanded: no cells were computed
            return
        slack = record.control.safe.slack(record.positions)  # (N,) m at t_k
        self.slack_m = np.minimum(self.slack_m, slack)

    def finish(self, sim, status):
        return {
            "safe_slack_m": {"min": float(self.slack_m.min()), "per_robot": self.slack_m.tolist()}
        }


sim = Simulation.from_scenario(load_scenario("guarded-fast"), world="kinematic")
sink = SafeSlack()
outcome = sim.run(200, sinks=[sink])  # 200 control steps of 0.01 s
print(f"{outcome.status.value}: {outcome.steps} steps")
print(
    f"smallest slack inside F_i: {1e3 * sink.slack_m.min():.2f} mm (robot {sink.slack_m.argmin()})"
)
print("per robot [mm]:", np.round(1e3 * sink.slack_m, 1).tolist())
assert outcome.summary["safe_slack_m"]["min"] == sink.slack_m.min()  # in the run's summary too
