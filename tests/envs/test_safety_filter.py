"""The paper's QP as a safety filter: least squares, the safe cells, the speed bound, and what
it buys a random policy in MuJoCo."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from covcomm.envs import CoverageEnv, clip_velocities
from covcomm.loop import build_network
from covcomm.motion import MotionStatus
from covcomm.safety_filter import COMMAND_DECELERATION_FRACTION, SafetyFilter, safe_set_room_m
from covcomm.scenario import load_scenario


def persistent_random_policy(n_robots: int, speed_mps: float, steps_per_draw: int, seed: int):
    """Every robot at full speed α in a random direction, re-drawn every ``steps_per_draw``."""
    rng = np.random.default_rng(seed)
    k = 0
    u = np.zeros((n_robots, 2))
    while True:
        if k % steps_per_draw == 0:
            th = rng.uniform(0.0, 2.0 * np.pi, n_robots)
            u = speed_mps * np.column_stack([np.cos(th), np.sin(th)])
        yield u
        k += 1


def _feasible_state(scenario_name: str = "guarded-fast"):
    """A network state where every c_i ≥ 0: the start, held still until routing settles."""
    s = load_scenario(scenario_name)
    net = build_network(s)
    state = net.initial_state(s.n_robots)
    x = s.initial_positions()
    for _ in range(400):
        seen = net.perceive(x, state)
        state = dataclasses.replace(state, multipliers=seen.routing.lam)
        if (seen.routing.c > 0).all():
            return s, net, seen
    raise AssertionError("routing did not settle at the start")


def test_robots_with_negative_constraint_stand_still():
    s = load_scenario("guarded-fast")
    f = SafetyFilter.from_scenario(s)
    net = f.network
    seen = net.perceive(s.initial_positions(), net.initial_state(s.n_robots))
    assert (seen.routing.c < 0).all()  # λ = 0 at the start: no flow yet
    out = f(seen, np.full((s.n_robots, 2), 0.3))
    assert np.array_equal(out.velocities, np.zeros((s.n_robots, 2)))
    assert (out.status == MotionStatus.STATIONARY).all()
    np.testing.assert_allclose(out.correction_mps, np.hypot(0.3, 0.3))


def test_an_admissible_command_passes_unchanged():
    s, net, seen = _feasible_state()
    f = SafetyFilter(net, control_period_s=s.motion.control_period_s)
    u = np.random.default_rng(0).normal(scale=1e-3, size=(s.n_robots, 2))  # 10 µm steps
    out = f(seen, u)
    assert (out.status == MotionStatus.MOVED).all()
    np.testing.assert_allclose(out.velocities, u, rtol=0, atol=1e-15)


def test_filter_agrees_with_the_reference_qp_solver():
    s, net, seen = _feasible_state()
    dt = s.motion.control_period_s
    exact = SafetyFilter(net, control_period_s=dt)
    piqp_net = dataclasses.replace(net, motion=dataclasses.replace(net.motion, solver="piqp"))
    reference = SafetyFilter(piqp_net, control_period_s=dt)
    rng = np.random.default_rng(1)
    sigma = s.motion.trust_region_m
    for _ in range(3):
        u = rng.uniform(-1.0, 1.0, (s.n_robots, 2))  # beyond α: the trust polygon binds
        a, b = exact(seen, u), reference(seen, u)
        assert np.array_equal(a.status, b.status)
        np.testing.assert_allclose(a.velocities * dt, b.velocities * dt, rtol=0, atol=1e-6 * sigma)
        # Least squares: the exact answer is no farther from the command than PIQP's.
        assert (a.correction_mps <= b.correction_mps + 1e-9).all()


def test_speed_limit_stops_within_the_room_left():
    s = load_scenario("guarded-fast")
    decel = 5.0
    f = SafetyFilter.from_scenario(s, braking_deceleration_mps2=decel)
    net = f.network
    seen = net.perceive(s.initial_positions(), net.initial_state(s.n_robots))
    z = f.speed_limits_m(seen, None)
    room = safe_set_room_m(seen, net.access_points, s.motion.ap_keepout_m) - f.options.tolerance_m
    assert (room > 0).all()
    b = COMMAND_DECELERATION_FRACTION * decel * s.motion.control_period_s**2
    np.testing.assert_allclose(z + z * z / (2.0 * b), room, rtol=1e-12)
    no_inertia = SafetyFilter.from_scenario(s)
    assert np.isinf(no_inertia.speed_limits_m(seen, None)).all()


def test_bad_commands_are_refused():
    s = load_scenario("guarded-fast")
    f = SafetyFilter.from_scenario(s)
    seen = f.network.perceive(s.initial_positions(), f.network.initial_state(s.n_robots))
    with pytest.raises(ValueError, match=r"velocities must be \(14, 2\), got shape \(2,\)"):
        f(seen, np.zeros(2))
    with pytest.raises(ValueError, match="velocities must be finite"):
        f(seen, np.full((14, 2), np.nan))
    with pytest.raises(ValueError, match="margin_m=-1.0 must be >= 0"):
        SafetyFilter.from_scenario(s, margin_m=-1.0)
    with pytest.raises(TypeError, match="velocities must be real numbers, got .* complex128"):
        f(seen, np.zeros((14, 2), dtype=complex))
    with pytest.raises(TypeError, match="velocities must be real numbers, got .* bool"):
        f(seen, np.zeros((14, 2), dtype=bool))


@pytest.mark.parametrize("decel", [None, 5.0], ids=["no-inertia", "inertia"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -0.1])
def test_bad_point_speeds_are_refused(decel: float | None, bad: float) -> None:
    """A NaN or infinite speed would make every braking margin NaN or infinite and stop
    every robot as failed; a negative one is no speed."""
    s = load_scenario("guarded-fast")
    f = SafetyFilter.from_scenario(s, braking_deceleration_mps2=decel)
    seen = f.network.perceive(s.initial_positions(), f.network.initial_state(s.n_robots))
    speed = np.full(s.n_robots, 0.05)
    speed[3] = bad
    with pytest.raises(ValueError, match=rf"point_speed\[3\]={bad} must be a finite speed >= 0"):
        f(seen, np.zeros((s.n_robots, 2)), point_speed=speed)
    if decel is not None:
        with pytest.raises(ValueError, match=r"point_speed\[3\]"):
            f.margins_m(speed, s.n_robots)
    with pytest.raises(TypeError, match="point_speed must be real numbers"):
        f(seen, np.zeros((s.n_robots, 2)), point_speed=np.zeros(s.n_robots, dtype=complex))
    out = f(seen, np.zeros((s.n_robots, 2)), point_speed=np.full(s.n_robots, 0.05))
    assert np.isfinite(out.velocities).all()


def test_kinematic_filtered_steps_stay_in_their_safe_cells():
    """Every filtered step ends inside F_i (its halfspaces, exactly) and outside the keep-outs,
    at most α fast, with no contact and points ≥ 2ρ apart."""
    env = CoverageEnv("guarded-fast", world="kinematic", safety_filter=True)
    env.reset(seed=0)
    s = env.scenario
    policy = persistent_random_policy(env.n_robots, env.speed_mps, 100, seed=1)
    ap = s.access_points()
    moved = 0
    for _ in range(400):
        seen = env.perception
        t = env.transition(clip_velocities(next(policy), env.speed_mps, env.n_robots))
        x1 = t.record.world.positions
        safe = seen.safe
        assert (safe.offset - np.einsum("ej,ej->e", safe.normal, x1[safe.cell]) >= 0).all()
        assert (np.linalg.norm(x1[:, None] - ap[None], axis=2) >= s.motion.ap_keepout_m).all()
        speed = np.hypot(*t.info["velocities"].T)
        assert (speed <= s.motion.trust_region_m / s.motion.control_period_s).all()
        assert t.info["contacts"] == 0
        assert t.info["min_point_separation_m"] >= 2 * s.motion.safety_margin_m
        moved += int(np.count_nonzero(t.filtered.status == MotionStatus.MOVED))
    assert moved > 100 * env.n_robots  # the filter let the policy move (not just stand still)
    assert env.sim.world.monitors.min_point_separation_m >= 2 * s.motion.safety_margin_m


def _mujoco_run(safety_filter: bool, seconds: float, *, stop_at_contact: bool):
    env = CoverageEnv("guarded-fast", world="mujoco", safety_filter=safety_filter)
    env.reset(seed=0)
    steps_per_s = int(round(1.0 / env.control_period_s))
    policy = persistent_random_policy(env.n_robots, env.speed_mps, steps_per_s, seed=1)
    contacts, separation, fastest = 0, np.inf, 0.0
    for _ in range(int(seconds * steps_per_s)):
        _, _, terminated, truncated, info = env.step(next(policy))
        contacts += info["contacts"]
        separation = min(separation, info["min_point_separation_m"])
        fastest = max(fastest, float(np.hypot(*info["velocities"].T).max()))
        assert not (terminated or truncated)
        if stop_at_contact and contacts:
            break
    return env, contacts, separation, fastest


def test_mujoco_random_policy_is_safe_with_the_filter_and_collides_without():
    """20 s of robots at full speed in random directions, re-drawn every second: with the
    filter no contact and the points ≥ 2ρ apart; without it, contacts within the first
    second."""
    env, contacts, separation, fastest = _mujoco_run(True, 20.0, stop_at_contact=False)
    two_rho = 2 * env.scenario.motion.safety_margin_m
    monitors = env.sim.world.monitors
    assert contacts == 0 and not monitors.any_contact
    assert separation >= two_rho
    assert monitors.min_point_separation_m >= two_rho
    assert fastest <= env.speed_mps

    env, contacts, _, _ = _mujoco_run(False, 20.0, stop_at_contact=True)
    assert contacts > 0
    assert env.sim.t_s <= 1.0
    assert sum(env.sim.world.monitors.contact_events.values()) == contacts


def test_the_filter_is_an_algorithm_module():
    """Building and calling the filter imports neither a simulator, a logger nor an RL API."""
    code = (
        "import sys, numpy as np; from covcomm.scenario import load_scenario; "
        "from covcomm.safety_filter import SafetyFilter; s = load_scenario('guarded-fast'); "
        "f = SafetyFilter.from_scenario(s, braking_deceleration_mps2=5.0); n = f.network; "
        "f(n.perceive(s.initial_positions(), n.initial_state(14)), np.zeros((14, 2))); "
        "bad = {'mujoco', 'rerun', 'gymnasium', 'pettingzoo'} & set(sys.modules); "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[2])
