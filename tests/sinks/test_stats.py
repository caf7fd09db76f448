"""Tests for covcomm.sinks.stats: every figure of the summary sections from a scripted run
whose answers are known (coverage, constraint, stationarity, solver, safety, speed), and the
world's maxima taken as the maximum over robots, not their mean."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from covcomm.motion import MotionPlan, MotionStatus
from covcomm.scenario import load_scenario
from covcomm.sinks.stats import StatsSink
from covcomm.summary import verdict

S = load_scenario("paper-fast")  # ρ = 0.08, α = 0.5, transient 1 s
N, DT = 3, 0.01
M, IN, F, R, ST = (
    int(MotionStatus.MOVED),
    int(MotionStatus.INFEASIBLE),
    int(MotionStatus.FAILED),
    int(MotionStatus.RECOVERY),
    int(MotionStatus.STATIONARY),
)


def sim(transient_s: float = 0.02) -> SimpleNamespace:
    scenario = dataclasses.replace(
        S, verdict=dataclasses.replace(S.verdict, transient_s=transient_s)
    )
    return SimpleNamespace(
        n_robots=N,
        control_period_s=DT,
        phi_mass=0.5,
        scenario=scenario,
        steps_for=lambda s: int(round(s / DT)),
        world=SimpleNamespace(),  # a world without the Robotarium's rules
    )


# Five scripted steps: H, c (N,), statuses (N,), step lengths (N,) m, tracking error (N,) m,
# min point separation, min body gap, outside safe (N,).
STEPS = [
    (0.30, [-0.2, -0.1, -0.3], [ST, ST, ST], [0, 0, 0], [0, 0, 0], 0.20, 0.05, [0, 0, 0]),
    (0.32, [0.0, 0.1, 0.2], [M, M, IN], [1e-3, 2e-3, 0], [1e-4, 0, 0], 0.19, 0.04, [0, 0, 0]),
    (0.31, [0.1, -0.05, 0.0], [M, ST, IN], [3e-3, 0, 0], [0, 5e-4, 0], 0.21, 0.03, [0, 1, 0]),
    (0.35, [0.0, 0.0, -0.01], [R, M, F], [4e-3, 1e-3, 0], [0, 0, 2e-4], 0.17, 0.06, [0, 1, 0]),
    (0.36, [0.0, 0.0, 0.0], [M, M, M], [1e-3, 1e-3, 1e-3], [0, 0, 0], 0.18, 0.05, [0, 0, 0]),
]


def step_record(k: int, row: tuple) -> SimpleNamespace:
    h, c, status, length, track, sep, gap, outside = row
    plan = MotionPlan(
        steps=np.stack([np.asarray(length, float), np.zeros(N)], axis=1),
        status=np.asarray(status, dtype=np.int64),
    )
    control = SimpleNamespace(
        coverage=SimpleNamespace(coverage=h),
        routing=SimpleNamespace(c=np.asarray(c, dtype=float)),
        plan=plan,
    )
    world = SimpleNamespace(min_point_separation_m=sep, min_body_gap_m=gap)
    return SimpleNamespace(
        k=k,
        control=control,
        scored=control,
        world=world,
        tracking_error=np.asarray(track, dtype=float),
        outside_safe=np.asarray(outside, dtype=bool),
    )


def monitors() -> SimpleNamespace:
    kinds = ("robot_robot", "robot_wall", "robot_ap")
    return SimpleNamespace(
        contact_events=dict(zip(kinds, (0, 4, 1), strict=True)),
        contact_onsets=dict(zip(kinds, (0, 2, 1), strict=True)),
        max_penetration_m=dict(zip(kinds, (0.0, 2e-3, 1e-3), strict=True)),
        max_point_speed=np.array([0.1, 0.52, 0.2]),
        max_body_speed=np.array([0.3, 0.1, 0.45]),
    )


def scripted(transient_s: float = 0.02) -> dict:
    s = sim(transient_s)
    sink = StatsSink()
    sink.start(s)
    sink.on_step(SimpleNamespace(control=None, scored=None))  # no account of the step: skipped
    for k, row in enumerate(STEPS):
        sink.on_step(step_record(k, row))
    return sink.fragment(s, monitors())


def test_coverage_and_communication_figures() -> None:
    f = scripted()
    assert f["steps"] == 5 and f["sim_time_s"] == pytest.approx(0.05)
    cov = f["coverage"]
    assert (cov["initial"], cov["final"], cov["phi_mass"]) == (0.30, 0.36, 0.5)
    assert cov["final_ratio"] == pytest.approx(0.72)
    assert cov["min_increment"] == pytest.approx(-0.01)  # 0.32 → 0.31
    # Steps that start feasible: after step 1 (all c ≥ 0) and step 4; increments −0.01, 0.01.
    assert cov["min_increment_while_feasible"] == pytest.approx(-0.01)
    com = f["communication"]
    assert com["min_constraint"] == -0.3
    assert com["max_violation"] == pytest.approx(0.3)
    assert com["first_feasible_s"] == pytest.approx(0.01)  # step 1
    assert com["max_violation_after_feasible"] == pytest.approx(0.05)  # step 2
    # Transient 0.02 s = 2 steps: steps 2–4 count, worst 0.05 at step 2.
    assert com["max_violation_after_transient"] == pytest.approx(0.05)
    # c < 0: 3 robots at step 0, 1 at step 2, 1 at step 3 → 5 of 15 robot-steps.
    assert com["violation_time_fraction"] == pytest.approx(5 / 15)
    assert com["unscored_steps"] == com["unscored_steps_after_transient"] == 0


def test_a_step_the_referee_could_not_score_is_counted() -> None:
    """A step whose c is NaN (the routing reference failed) adds nothing to the violation and
    is counted as unscored — after the transient too when it falls there (the verdict then
    does not hold the bound: ``tests/covcomm/test_summary.py``)."""
    s = sim(0.02)
    for k_nan, after in [(1, 0), (3, 1)]:
        sink = StatsSink()
        sink.start(s)
        for k, row in enumerate(STEPS):
            if k == k_nan:
                row = (row[0], [np.nan] * N, *row[2:])
            sink.on_step(step_record(k, row))
        com = sink.fragment(s, monitors())["communication"]
        assert com["unscored_steps"] == 1 and com["unscored_steps_after_transient"] == after
        assert com["max_violation_after_transient"] == pytest.approx(0.05)  # step 2's


def test_transient_longer_than_the_run_gives_no_headline_violation() -> None:
    com = scripted(transient_s=0.05)["communication"]
    assert com["max_violation_after_transient"] is None
    assert scripted(transient_s=0.04)["communication"]["max_violation_after_transient"] == 0.0


def test_stationarity_and_solver_figures() -> None:
    f = scripted()
    # Not moving (neither MOVED nor RECOVERY): robot 0 at step 0; robot 1 at 0 and 2; robot 2
    # at 0–3.
    assert f["stationary_fraction"] == pytest.approx([1 / 5, 2 / 5, 4 / 5])
    assert f["mean_stationary_fraction"] == pytest.approx(7 / 15)
    # Switches: robot 0 once (0→1), robot 1 three times (0→1, 1→2, 2→3), robot 2 once (3→4).
    assert f["chatter_switches_per_s"] == pytest.approx((5 / 3) / 0.05)
    sol = f["solver"]
    assert (sol["qp_infeasible"], sol["qp_failures"], sol["recovery_steps"]) == (2, 1, 1)
    assert sol["max_stuck_s"] == pytest.approx(0.03)  # robot 2, steps 1–3
    assert sol["robots_stuck_over_0p5s"] == 0


def test_safety_and_speed_figures_and_their_verdict() -> None:
    """The fastest robot's speed (0.52 m/s, not the mean 0.273) and 2ρ = 0.16 m (not ρ) reach
    the summary, so the verdict finds α broken by 0.02 m/s and the points 0.01 m over 2ρ."""
    f = scripted()
    saf, spd = f["safety"], f["speed"]
    assert saf["contacts"] == {"robot_robot": 0, "robot_wall": 4, "robot_ap": 1}
    assert saf["contact_onsets"] == {"robot_robot": 0, "robot_wall": 2, "robot_ap": 1}
    assert saf["max_penetration_m"]["robot_wall"] == 2e-3
    assert saf["min_point_separation_m"] == 0.17 and saf["min_body_gap_m"] == 0.03
    assert saf["two_rho_m"] == pytest.approx(0.16, abs=1e-15)
    assert saf["time_outside_safe_robot_s"] == pytest.approx(0.02)
    assert saf["robots_outside_safe"] == 1
    assert spd["max_point_speed_mps"] == 0.52 and spd["max_body_speed_mps"] == 0.45
    assert spd["alpha_mps"] == 0.5 and spd["trust_region_m"] == 0.005
    assert spd["max_step_m"] == pytest.approx(4e-3, rel=1e-15)
    assert f["tracking"]["max_error_m"] == 5e-4
    summary = {**f, "converged": False, "convergence_time_s": None}
    v = verdict(summary, n_robots=N, violation_fraction=0.1)
    assert v["speed_within_alpha"]["holds"] is False
    assert v["speed_within_alpha"]["margin"] == pytest.approx(-0.02)
    assert v["points_2rho_apart"]["holds"] is True
    assert v["points_2rho_apart"]["margin"] == pytest.approx(0.01)
    assert v["bodies_never_touch"]["holds"] is False


def test_no_steps_and_no_monitors() -> None:
    s = sim()
    sink = StatsSink()
    sink.start(s)
    f = sink.fragment(s, None)
    assert f["steps"] == 0 and f["coverage"]["initial"] is None
    assert f["communication"]["first_feasible_s"] is None
    assert f["communication"]["max_violation_after_feasible"] is None
    assert f["speed"]["max_point_speed_mps"] is None
    assert f["safety"]["min_point_separation_m"] is None
    assert not math.isnan(f["mean_stationary_fraction"])


def run_statuses(statuses: np.ndarray, c: float = 0.0) -> dict:
    """A run whose steps have the given (S, N) statuses (c_i = ``c`` throughout)."""
    s = sim()
    sink = StatsSink()
    sink.start(s)
    for k, st in enumerate(statuses):
        row = (0.3, [c] * N, st.tolist(), [0, 0, 0], [0, 0, 0], 0.2, 0.05, [0, 0, 0])
        sink.on_step(step_record(k, row))
    return sink.fragment(s, monitors())["solver"] | {"frag": sink.fragment(s, None)}


def test_longest_stuck_run_per_robot() -> None:
    """Robot 0 infeasible for 50 steps (0.5 s: not over 0.5 s), moves, then 3 steps; robot 1
    failed for 51 steps (0.51 s: over); robot 2 always moves. Runs end when the robot moves
    and when nobody is stuck."""
    st = np.full((110, N), M)
    st[0:50, 0] = IN
    st[60:63, 0] = IN
    st[5:56, 1] = F
    sol = run_statuses(st)
    assert sol["max_stuck_s"] == pytest.approx(0.51)
    assert sol["robots_stuck_over_0p5s"] == 1
    assert (sol["qp_infeasible"], sol["qp_failures"]) == (53, 51)
    short = st.copy()
    short[5:56, 1] = M  # robot 0 alone: its 50-step run
    assert run_statuses(short)["max_stuck_s"] == pytest.approx(0.5)
    assert run_statuses(short)["robots_stuck_over_0p5s"] == 0


def test_one_step_and_no_monitors() -> None:
    """One step with every c_i < 0: violation in all N robot-steps of 1; without monitors the
    contact counts are zero."""
    f = run_statuses(np.full((1, N), ST), c=-0.1)["frag"]
    assert f["communication"]["violation_time_fraction"] == 1.0
    assert f["stationary_fraction"] == [1.0, 1.0, 1.0]
    assert f["safety"]["contacts"] == {"robot_robot": 0, "robot_wall": 0, "robot_ap": 0}
    assert f["safety"]["contact_onsets"] == {"robot_robot": 0, "robot_wall": 0, "robot_ap": 0}
    assert f["safety"]["max_penetration_m"] == {
        "robot_robot": 0.0, "robot_wall": 0.0, "robot_ap": 0.0}  # fmt: skip


def test_finish_reads_the_worlds_monitors() -> None:
    s = sim()
    s.world = SimpleNamespace(monitors=monitors())
    sink = StatsSink()
    sink.start(s)
    for k, row in enumerate(STEPS):
        sink.on_step(step_record(k, row))
    out = sink.finish(s, None)
    assert out == sink.fragment(s, monitors())
    assert out["speed"]["max_point_speed_mps"] == 0.52 and "comms" not in out
    empty = StatsSink()
    empty.start(s)  # no steps: the monitors are not read
    assert empty.finish(s, None)["safety"]["contacts"]["robot_wall"] == 0
