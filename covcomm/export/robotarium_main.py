"""A Robotarium submission of covcomm: communication-aware coverage control (Algorithm 1).

Written by ``covcomm export robotarium``; run it from its folder (``python main.py``). It needs
numpy, scipy and shapely (the Robotarium's library list) and the plain modules beside it
(arena, geometry, coverage, routing, motion, network, …: the testbed's own algorithm). The
numbers — the scenario mapped into the Robotarium's arena — are in ``submission.json``.

Every Robotarium step (0.033 s) it reads the poses, takes the controlled points
p = c + d (cos θ, sin θ) as the robots' positions, runs one step of Algorithm 1 for the whole
team (cells, coverage, one routing update, each robot's motion QP), and sends each robot the
unicycle command that moves its point with the planned velocity u = δ / Δt:
v = cos θ uₓ + sin θ u_y, ω = (−sin θ uₓ + cos θ u_y) / d.

It runs on both Robotarium simulators: V2 (keyword-only constructor, ``r.debug()`` at the end)
and the older release on PyPI (``r.call_at_scripts_end()``); the end call is chosen by what the
simulator has. ``ROBOTARIUM_SHOW_FIGURE=0`` runs it without a figure.
"""

import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def load_parameters(folder: str = HERE) -> dict:
    """The submission's numbers (``submission.json``)."""
    with open(os.path.join(folder, "submission.json"), encoding="utf-8") as f:
        return json.load(f)


def build_network(p: dict):  # -> network.Network
    """The team's controller from the submission's numbers."""
    if HERE not in sys.path:
        sys.path.insert(0, HERE)
    from arena import Arena
    from channel import Channel
    from density import GaussianMixture, Sensing
    from motion import MotionOptions
    from network import Network
    from routing import DualRouter

    d = p["density"]
    return Network(
        arena=Arena(np.array(p["arena_vertices"], dtype=float)),
        density=GaussianMixture(
            weights=np.array(d["weights"]),
            means=np.array(d["means"]),
            covariances=np.array(d["covariances"]),
            scale=d["scale"],
            normalized=d["normalized"],
        ),
        sensing=Sensing(p["sensing_width_m"]),
        channel=Channel(p["channel"]["inner_m"], p["channel"]["outer_m"]),
        access_points=np.array(p["access_points"], dtype=float),
        router=DualRouter(**p["router"]),
        motion=MotionOptions(**p["motion"]),
        hessian_min=p["hessian_min"],
        hessian_max=p["hessian_max"],
        resume_threshold=p["resume_threshold"],
    )


def unicycle_commands(
    velocities: np.ndarray, headings: np.ndarray, lookahead_m: float
) -> np.ndarray:
    """Point velocities (N, 2) m/s → the Robotarium's 2 × N ``(v, ω)`` commands."""
    c, s = np.cos(headings), np.sin(headings)
    v = c * velocities[:, 0] + s * velocities[:, 1]
    w = (-s * velocities[:, 0] + c * velocities[:, 1]) / lookahead_m
    return np.vstack([v, w])


def main() -> None:
    p = load_parameters()
    import rps.robotarium as robotarium

    n = int(p["n_robots"])
    d = float(p["lookahead_m"])
    dt = float(p["step_s"])
    show = os.environ.get("ROBOTARIUM_SHOW_FIGURE", "1") != "0"
    initial = np.array(p["initial_conditions"], dtype=float).T  # 3 x N
    r = robotarium.Robotarium(
        number_of_robots=n, show_figure=show, initial_conditions=initial, sim_in_real_time=False
    )
    network = build_network(p)
    state = network.initial_state(n)
    steps = int(math.ceil(p["duration_s"] / dt - 1e-9))
    for _ in range(steps):
        poses = np.array(r.get_poses(), dtype=float)  # a copy: the older release hands its own
        heading = poses[2]
        points = poses[:2].T + d * np.column_stack([np.cos(heading), np.sin(heading)])
        out = network.step(points, state)
        state = out.state
        u = out.plan.steps / dt
        r.set_velocities(np.arange(n), unicycle_commands(u, heading, d))
        r.step()
    if hasattr(r, "debug"):
        r.debug()  # V2
    else:
        r.call_at_scripts_end()  # the older release


if __name__ == "__main__":
    main()
