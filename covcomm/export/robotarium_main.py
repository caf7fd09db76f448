"""A Robotarium submission of covcomm: communication-aware coverage control (Algorithm 1).

Written by ``covcomm export robotarium``; run it from its folder (``python main.py``). It needs
numpy, scipy, shapely and cvxopt (the Robotarium's library list) and the plain modules beside it
(arena, geometry, coverage, routing, motion, network, controller, robust, …: the testbed's own
algorithm and team controllers). The numbers — the scenario mapped into the Robotarium's arena,
and the team controller — are in ``submission.json``.

The team controller is the one ``submission.json`` names: ``paper`` or ``guarded`` (Algorithm 1
for the team, with the routing and motion settings of the numbers), or ``robust`` (Algorithm 1
with the guarded remedies inside a speed governor that plans at α_plan = α / (1 + κ), with κ
calibrated on the Robotarium's model at export time; capped multipliers; feasibility
restoration, whose centralised routing reference is solved with cvxopt here; the hold).

The Robotarium's drive-in brings the robots to well-spaced staging poses (the
``initial_conditions``); the script first takes each robot from there to its start point
(``approach``: every point steps towards its start inside its safe cell, the ρ-shrunk Voronoi
cell of paper eq. 20, so the points stay 2ρ apart), then runs the algorithm. Every Robotarium
step (0.033 s) it reads the poses, takes the controlled points
p = c + d (cos θ, sin θ) as the robots' positions, runs one step of Algorithm 1 for the whole
team (cells, coverage, the routing updates, each robot's motion QP; for ``robust`` its
mechanisms on top), and sends each robot the unicycle command that moves its point with the
planned velocity u = δ / Δt (eq. 26): v = cos θ uₓ + sin θ u_y, ω = (−sin θ uₓ + cos θ u_y) / d.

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
        move_tolerance=p["move_tolerance"],
    )


def build_controller(p: dict):  # -> controller.PaperController | robust.RobustController
    """The team controller ``p["controller"]`` names, from the submission's numbers: the
    testbed's :class:`PaperController` with its margin policy (``p["margins"]``), inside the
    :class:`RobustController` for ``robust`` (κ, α and the options in ``p["robust"]``)."""
    if HERE not in sys.path:
        sys.path.insert(0, HERE)
    from controller import PaperController

    inner = PaperController(build_network(p), **p["margins"])
    if p["controller"] != "robust":
        return inner
    import functools

    import robust
    import routing

    # The robust controller's feasibility restoration calls the centralised routing reference;
    # here it is solved with cvxopt (qpsolvers and PIQP are not on the Robotarium's list).
    robust.solve_reference = functools.partial(routing.solve_reference, solver="cvxopt")
    r = p["robust"]
    options = {k: tuple(v) if isinstance(v, list) else v for k, v in r["options"].items()}
    governor = robust.SpeedGovernor(
        speed_mps=float(r["speed_mps"]), control_period_s=float(p["step_s"]), kappa=r["kappa"]
    )
    opts = robust.RobustOptions(**options)
    robust.with_repair(inner, opts.repair_rounds)
    return robust.RobustController(inner, governor=governor, options=opts)


def unicycle_commands(
    velocities: np.ndarray, headings: np.ndarray, lookahead_m: float
) -> np.ndarray:
    """Point velocities (N, 2) m/s → the Robotarium's 2 × N ``(v, ω)`` commands."""
    c, s = np.cos(headings), np.sin(headings)
    v = c * velocities[:, 0] + s * velocities[:, 1]
    w = (-s * velocities[:, 0] + c * velocities[:, 1]) / lookahead_m
    return np.vstack([v, w])


def approach(r, p: dict, n: int) -> int:  # noqa: ANN001 (r: the Robotarium)
    """Drive every robot from the staging poses to its start point inside its safe cell (the
    motion QP of paper eq. 22 with the pull towards the start for ∇H and M = I); the steps it
    took (it stops at ``approach.tolerance_m`` or after ``approach.max_s``)."""
    if HERE not in sys.path:
        sys.path.insert(0, HERE)
    from arena import Arena
    from geometry import safe_cells, voronoi
    from motion import MotionOptions, plan_steps

    a, m = p["approach"], p["motion"]
    x0, x1, y0, y1 = a["boundaries_m"]
    room = Arena(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float))
    start = np.array(a["start_m"], dtype=float)
    d, dt = float(p["lookahead_m"]), float(p["step_s"])
    rho = float(m["safety_margin_m"])
    options = MotionOptions(
        trust_region_m=float(a["speed_mps"]) * dt,
        safety_margin_m=rho,
        ap_keepout_m=float(m["ap_keepout_m"]),
        recovery=True,
    )
    aps = np.array(p["access_points"], dtype=float)
    eye = np.tile(np.eye(2), (n, 1, 1))
    steps = int(math.ceil(float(a["max_s"]) / dt))
    for k in range(steps):
        poses = np.array(r.get_poses(), dtype=float)
        heading = poses[2]
        points = poses[:2].T + d * np.column_stack([np.cos(heading), np.sin(heading)])
        togo = start - points
        far = float(np.sqrt((togo * togo).sum(axis=1)).max())
        if far <= float(a["tolerance_m"]):
            print(f"At the start after {k} steps of approach (every point within {far:.4f} m)")
            r.set_velocities(np.arange(n), np.zeros((2, n)))
            r.step()  # get_poses() and step() alternate: the algorithm reads the poses next
            return k + 1
        # Towards the start with a quarter turned left: a robot head-on to an AP or another
        # robot slides past it instead of stopping (the step still closes on the start).
        pull = togo + 0.25 * np.column_stack([-togo[:, 1], togo[:, 0]])
        plan = plan_steps(
            positions=points,
            grad_coverage=pull,
            curvature=eye,
            constraint=np.ones(n),
            grad_constraint=np.zeros((n, 2)),
            allowed=np.ones(n, dtype=bool),
            safe=safe_cells(voronoi(points, room), room, rho),
            access_points=aps,
            options=options,
        )
        r.set_velocities(np.arange(n), unicycle_commands(plan.steps / dt, heading, d))
        r.step()
    print(f"Approach stopped after {steps} steps, a point {far:.4f} m from its start")
    return steps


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
    approach(r, p, n)
    controller = build_controller(p)
    controller.reset(n)
    if p["controller"] == "robust":
        g = p["robust"]
        print(f"robust: planning at {g['plan_speed_mps']:.4f} m/s = alpha / (1 + {g['kappa']:.4f})")
    steps = int(math.ceil(p["duration_s"] / dt - 1e-9))
    for _ in range(steps):
        poses = np.array(r.get_poses(), dtype=float)  # a copy: the older release hands its own
        heading = poses[2]
        points = poses[:2].T + d * np.column_stack([np.cos(heading), np.sin(heading)])
        out = controller.plan(points, previous=None)  # the Robotarium reports no interval
        u = out.plan.steps / dt
        r.set_velocities(np.arange(n), unicycle_commands(u, heading, d))
        r.step()
    if hasattr(r, "debug"):
        r.debug()  # V2
    else:
        r.call_at_scripts_end()  # the older release


if __name__ == "__main__":
    main()
