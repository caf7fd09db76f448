"""Tests for covcomm.loop.margins: extra_i = τ v_i + v_i²/2a + m_loc in closed form, the
window of commands in flight, the prediction's weights, and the policy's errors."""

from types import SimpleNamespace

import numpy as np
import pytest

from covcomm.loop.margins import MarginPolicy
from covcomm.sim.world import WorldStepReport

N = 4


def report(speed: np.ndarray) -> WorldStepReport:
    x = np.zeros((N, 2))
    return WorldStepReport(
        time_s=0.01,
        duration_s=0.01,
        positions=x,
        headings=np.zeros(N),
        body_positions=x,
        point_speed=speed,
        body_speed=speed,
        max_point_speed=speed,
        max_body_speed=speed,
        min_point_separation_m=1.0,
        min_robot_gap_m=1.0,
        min_wall_gap_m=1.0,
        min_ap_gap_m=1.0,
    )


V = np.array([0.0, 0.1, 0.3, 0.5])


def steps_of(speed_mps: np.ndarray, dt: float = 0.01) -> np.ndarray:
    return np.stack([speed_mps * dt, np.zeros(N)], axis=1)


def test_every_term_in_closed_form() -> None:
    """τ = 0.02 s, a = 4 m/s², m_loc = 3 mm: extra = 0.02 v + v²/8 + 0.003 (v measured, no
    command in flight yet)."""
    p = MarginPolicy(braking_deceleration_mps2=4.0, latency_s=0.02, localization_margin_m=0.003)
    np.testing.assert_allclose(
        p.extra(report(V), N), 0.02 * V + V**2 / 8.0 + 0.003, rtol=1e-15, atol=0
    )
    # At v = 0.5: 0.01 + 0.03125 + 0.003.
    assert p.extra(report(V), N)[3] == pytest.approx(0.04425, rel=1e-14)
    # Before any report only the localisation margin is known.
    np.testing.assert_array_equal(p.extra(None, N), np.full(N, 0.003))


def test_braking_lag_adds_tau_b_v_to_the_braking_term_only() -> None:
    """a = 4 m/s², τ_b = 0.017 s: extra = v²/8 + 0.017 v; without a deceleration the lag is
    no margin at all (a world that stops robots at once)."""
    p = MarginPolicy(braking_deceleration_mps2=4.0, braking_lag_s=0.017)
    np.testing.assert_allclose(p.extra(report(V), N), V**2 / 8.0 + 0.017 * V, rtol=1e-15)
    assert p.extra(report(V), N)[3] == pytest.approx(0.03125 + 0.0085, rel=1e-14)
    assert MarginPolicy(braking_lag_s=0.017).extra(report(V), N) is None


def test_friction_limited_braking_is_the_scenarios_not_the_worlds() -> None:
    """``motion.braking_friction_limited`` on a controller's copy of the scenario takes the
    friction limit even where the world was built without it (the guarded controller on a
    μ = 0.4 floor brakes as guarded-fast does)."""
    from covcomm import Simulation, load_scenario
    from covcomm.scenario import apply_overrides

    plain = apply_overrides(load_scenario("paper-fast"), ["physics.friction=0.4"])
    world = Simulation.from_scenario(plain, world="mujoco").world
    assert world.friction_deceleration_mps2 < world.braking_deceleration_mps2  # built without
    flagged = apply_overrides(plain, ["motion.braking_margin=true"])
    assert MarginPolicy.from_scenario(flagged, world).braking_deceleration_mps2 == (
        world.braking_deceleration_mps2
    )
    limited = apply_overrides(flagged, ["motion.braking_friction_limited=true"])
    assert MarginPolicy.from_scenario(limited, world).braking_deceleration_mps2 == (
        world.friction_deceleration_mps2
    )
    guarded = Simulation.from_scenario(
        apply_overrides(plain, ["controller=guarded"]), world="mujoco"
    ).controller
    reference = Simulation.from_scenario(
        apply_overrides(load_scenario("guarded-fast"), ["physics.friction=0.4"]), world="mujoco"
    ).controller
    assert guarded.margins.braking_deceleration_mps2 == reference.margins.braking_deceleration_mps2


def test_each_term_alone() -> None:
    np.testing.assert_allclose(
        MarginPolicy(braking_deceleration_mps2=2.0).extra(report(V), N), V**2 / 4.0, rtol=1e-15
    )
    np.testing.assert_allclose(MarginPolicy(latency_s=0.05).extra(report(V), N), 0.05 * V)
    assert MarginPolicy().extra(report(V), N) is None
    assert MarginPolicy(braking_deceleration_mps2=2.0).extra(None, N) is None


def test_latency_window_holds_the_last_ceil_tau_over_dt_commands() -> None:
    """τ = 25 ms, Δt = 10 ms: three commands in flight; v is the larger of the measured speed
    and the fastest of the last three commands (an older, faster one no longer counts)."""
    p = MarginPolicy(latency_s=0.025, control_period_s=0.01, braking_deceleration_mps2=5.0)
    commands = [np.full(N, 0.9), np.full(N, 0.2), np.array([0.4, 0.0, 0.0, 0.0]), np.zeros(N)]
    for c in commands:
        p.record(steps_of(c))
    assert p.commands_in_flight == 3
    v = np.maximum(V, np.array([0.4, 0.2, 0.2, 0.2]))
    np.testing.assert_allclose(p.extra(report(V), N), 0.025 * v + v**2 / 10.0, rtol=1e-14)
    p.reset()
    assert p.commands_in_flight == 0
    np.testing.assert_allclose(p.extra(report(V), N), 0.025 * V + V**2 / 10.0, rtol=1e-14)


@pytest.mark.parametrize(("tau", "held"), [(0.01, 1), (0.03, 3), (0.031, 4), (0.001, 1)])
def test_commands_in_flight_round_up(tau: float, held: int) -> None:
    p = MarginPolicy(latency_s=tau, control_period_s=0.01)
    for _ in range(6):
        p.record(steps_of(V))
    assert p.commands_in_flight == held


def test_prediction_weights_and_positions() -> None:
    """τ_p = 25 ms over Δt = 10 ms: weights [1, 1, 0.5], newest first; x̂ adds them."""
    p = MarginPolicy(prediction_latency_s=0.025, control_period_s=0.01)
    np.testing.assert_allclose(p.prediction_weights, [1.0, 1.0, 0.5], rtol=1e-12)
    assert MarginPolicy(prediction_latency_s=0.02).prediction_weights == [1.0, 1.0]
    assert MarginPolicy().prediction_weights == []
    x = np.arange(2 * N, dtype=float).reshape(N, 2)
    assert MarginPolicy().predict(x) is x
    steps = [np.full((N, 2), 10.0**-k) for k in range(1, 5)]  # oldest first
    for s in steps:
        p.record(s)
    expected = x + steps[3] + steps[2] + 0.5 * steps[1]
    np.testing.assert_allclose(p.predict(x), expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(x, np.arange(2 * N, dtype=float).reshape(N, 2))  # untouched


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"braking_deceleration_mps2": 0.0}, "braking_deceleration_mps2=0.0 must be > 0 or None"),
        ({"latency_s": -0.01}, r"latency_s=-0.01 must be finite and >= 0"),
        ({"localization_margin_m": np.nan}, r"localization_margin_m=nan must be finite"),
        ({"prediction_latency_s": np.inf}, r"prediction_latency_s=inf must be finite"),
        ({"control_period_s": 0.0}, r"control_period_s=0.0 must be finite and > 0"),
    ],
)
def test_bad_values_are_refused_by_name(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        MarginPolicy(**kwargs)


def test_small_decelerations_and_no_latency_window() -> None:
    assert MarginPolicy(braking_deceleration_mps2=0.5).extra(report(V), N)[3] == 0.25
    p = MarginPolicy(braking_deceleration_mps2=0.5)
    p.record(steps_of(V))
    assert p.commands_in_flight == 0  # no latency: no command is in flight


def test_integer_positions_are_predicted_in_floats() -> None:
    p = MarginPolicy(prediction_latency_s=0.01, control_period_s=0.01)
    p.record(np.full((N, 2), 0.25))
    out = p.predict(np.ones((N, 2), dtype=int))
    np.testing.assert_array_equal(out, np.full((N, 2), 1.25))


@pytest.mark.parametrize("flag", ["braking", "latency", "prediction", "localization"])
def test_from_scenario_turns_on_exactly_the_flagged_term(flag: str) -> None:
    """Each scenario switch turns on its own term, from the world's braking capability or
    the actuation latency, and nothing else."""
    from covcomm.scenario import apply_overrides, load_scenario

    sets = {
        "braking": ["motion.braking_margin=true"],
        "latency": ["motion.latency_margin=true"],
        "prediction": ["motion.predict_latency=true"],
        "localization": ["localization.noise_std_m=0.002", "motion.localization_margin_sigmas=2"],
    }[flag]
    off = [
        "motion.braking_margin=false",
        "motion.latency_margin=false",
        "motion.predict_latency=false",
        "motion.localization_margin_sigmas=0",
    ]
    dt = ["motion.control_period_s=0.02", "actuation.latency_s=0.03"]
    s = apply_overrides(load_scenario("guarded-fast"), [*off, *dt, *sets])
    world = SimpleNamespace(braking_deceleration_mps2=3.0)
    p = MarginPolicy.from_scenario(s, world)
    assert p.control_period_s == 0.02
    assert p.braking_deceleration_mps2 == (3.0 if flag == "braking" else None)
    assert p.latency_s == (0.03 if flag == "latency" else 0.0)
    expected = [1.0, pytest.approx(0.5)] if flag == "prediction" else []  # 0.03 s = 1.5 Δt
    assert p.prediction_weights == expected
    assert p.localization_margin_m == pytest.approx(0.004 if flag == "localization" else 0.0)
