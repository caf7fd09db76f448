"""Tests for covcomm.loop.stop: the convergence time of :class:`Converged` on trajectories
whose answer is known, each condition of the strict test on its own."""

from types import SimpleNamespace

import numpy as np
import pytest

from covcomm.loop.stop import Converged
from covcomm.motion import MotionPlan, MotionStatus

N, DT = 3, 0.01
SIM = SimpleNamespace(control_period_s=DT)


def record(k, targets, *, c=0.0, status=MotionStatus.MOVED, control=True):
    plan = MotionPlan(steps=np.zeros((N, 2)), status=np.full(N, int(status)))
    out = SimpleNamespace(plan=plan, targets=targets, routing=SimpleNamespace(c=np.full(N, c)))
    return SimpleNamespace(k=k, control=out if control else None, scored=out if control else None)


def arrive_at(k_last_move, steps=80, speed_m=1e-3):
    """Targets of robots that advance ``speed_m`` a step through step ``k_last_move``, then
    hold: (steps, N, 2)."""
    k = np.minimum(np.arange(steps), k_last_move) + 1
    x = np.zeros((steps, N, 2))
    x[:, :, 0] = speed_m * k[:, None] * np.arange(1, N + 1)
    return x


def run(conv, targets, **kw):
    conv.start(SIM)
    stopped_at = None
    for k, t in enumerate(targets):
        conv.on_step(record(k, t, **{n: v(k) for n, v in kw.items()}))
        if stopped_at is None and conv(record(k, t)):
            stopped_at = k
    return conv.finish(SIM, None), stopped_at


def test_convergence_time_is_the_first_still_step():
    """Last move at step 29, window 10: the first window of still steps is 30–39, so the run
    converged at step 30, 0.30 s, and the stop fires after step 39."""
    out, stopped_at = run(Converged(10, 1e-4), arrive_at(29))
    assert out == {"converged": True, "convergence_time_s": pytest.approx(30 * DT, abs=1e-15)}
    assert stopped_at == 39


def test_window_length_and_threshold():
    """The net step is the window's mean: the fastest robot advances 3 mm a step. Window 5
    and 0.1 mm: converged at step 30 again. Threshold 3.01 mm: the first full window (steps
    1–5) passes, 0.01 s. Threshold 2.99 mm: the window of steps 26–30 holds 4 moving steps
    of 5, a mean of 2.4 mm, the first below: 0.26 s."""
    out, _ = run(Converged(5, 1e-4), arrive_at(29))
    assert out["convergence_time_s"] == pytest.approx(30 * DT)
    out, _ = run(Converged(5, 3.01e-3), arrive_at(29))  # fastest robot: 3 mm a step
    assert out["convergence_time_s"] == pytest.approx(1 * DT)
    out, _ = run(Converged(5, 2.99e-3), arrive_at(29))
    assert out["convergence_time_s"] == pytest.approx(26 * DT)


def test_infeasible_robots_delay_convergence():
    """Still from step 30, but c_i < 0 until step 49: the first step at which the window is
    still and every c_i ≥ 0 now is 50, so the window started at 41."""
    out, stopped_at = run(Converged(10, 1e-4), arrive_at(29), c=lambda k: -1.0 if k < 50 else 0.0)
    assert out["convergence_time_s"] == pytest.approx(41 * DT)
    assert stopped_at == 50


def test_frozen_robots_are_not_converged():
    """Robots kept still by Algorithm 1 (STATIONARY) never converge; free in exactly half the
    window (5 of 10 steps) counts as free."""
    out, stopped_at = run(
        Converged(10, 1e-4), arrive_at(29), status=lambda k: MotionStatus.STATIONARY
    )
    assert out == {"converged": False, "convergence_time_s": None} and stopped_at is None
    half = run(
        Converged(10, 1e-4),
        arrive_at(29),
        status=lambda k: MotionStatus.MOVED if k % 2 else MotionStatus.INFEASIBLE,
    )[0]
    assert half["convergence_time_s"] == pytest.approx(30 * DT)
    less = run(
        Converged(10, 1e-4),
        arrive_at(29),
        status=lambda k: MotionStatus.MOVED if k % 3 == 0 else MotionStatus.INFEASIBLE,
    )[0]
    assert less["converged"] is False


def test_report_only_and_steps_without_a_controller():
    """stop=False reports the time but never stops; user-commanded steps (no control) are
    skipped."""
    conv = Converged(10, 1e-4, stop=False)
    out, stopped_at = run(conv, arrive_at(29))
    assert out["convergence_time_s"] == pytest.approx(30 * DT) and stopped_at is None
    conv = Converged(10, 1e-4)
    conv.start(SIM)
    for k, t in enumerate(arrive_at(0)):
        conv.on_step(record(k, t, control=False))
    assert conv.finish(SIM, None)["converged"] is False


def test_window_must_be_positive():
    with pytest.raises(ValueError, match="window_steps=0 must be >= 1"):
        Converged(0, 1e-4)


def test_a_robot_moving_exactly_the_threshold_is_not_still():
    """Net step exactly step_m (2⁻¹⁰ m a step, window 4: exact in binary) is not below it."""
    x = np.zeros((40, N, 2))
    x[:, :, 0] = 2.0**-10 * np.arange(1, 41)[:, None]
    out, _ = run(Converged(4, 2.0**-10), x)
    assert out["converged"] is False
    out, _ = run(Converged(4, np.nextafter(2.0**-10, 1.0)), x)
    assert out["convergence_time_s"] == pytest.approx(1 * DT)


def test_free_count_slides_with_the_window():
    """Free (MOVED) in blocks of 5 of every 10 steps: every window of 10 holds exactly 5, half,
    so the still robots converge at step 30; blocks of 4 of 10 never do."""
    half = run(
        Converged(10, 1e-4),
        arrive_at(29),
        status=lambda k: MotionStatus.MOVED if k % 10 < 5 else MotionStatus.INFEASIBLE,
    )[0]
    assert half["convergence_time_s"] == pytest.approx(30 * DT)
    less = run(
        Converged(10, 1e-4),
        arrive_at(29),
        status=lambda k: MotionStatus.MOVED if k % 10 < 4 else MotionStatus.INFEASIBLE,
    )[0]
    assert less["converged"] is False


def test_window_of_one_step_and_from_scenario():
    out, _ = run(Converged(1, 1e-4), arrive_at(29))
    assert out["convergence_time_s"] == pytest.approx(30 * DT)
    from covcomm.scenario import apply_overrides, load_scenario

    s = apply_overrides(
        load_scenario("paper-fast"),
        [
            "run.convergence_window_s=0.25",
            "run.convergence_step_m=2e-5",
            "run.stop_when_converged=false",
        ],
    )
    c = Converged.from_scenario(s)
    assert (c.window, c.step_m, c.stop) == (25, 2e-5, False)
    short = Converged.from_scenario(
        apply_overrides(s, ["run.convergence_window_s=0.001", "run.stop_when_converged=true"])
    )
    assert short.window == 1 and short.stop is True


def test_still_robots_seen_through_localisation_noise_converge():
    """Robots truly still, seen with 1 mm of noise at every step: the targets the controller
    planned (seen position + a zero step) wander by √2 mm between two steps, far above the
    10 µm threshold, but the test measures where the steps take the true points."""
    rng = np.random.default_rng(3)
    truth = np.zeros((N, 2))
    conv = Converged(10, 1e-5)
    conv.start(SIM)
    for k in range(40):
        seen = truth + rng.normal(0.0, 1e-3, (N, 2))
        rec = record(k, seen)  # targets: the seen positions, zero steps
        rec.positions = seen
        rec.start = SimpleNamespace(positions=truth)
        conv.on_step(rec)
    # converged from the first full window on
    assert conv.finish(SIM, None) == {"converged": True, "convergence_time_s": DT}
    # the same steps judged on the seen positions never converge
    blind = Converged(10, 1e-5)
    blind.start(SIM)
    for k in range(40):
        blind.on_step(record(k, truth + rng.normal(0.0, 1e-3, (N, 2))))
    assert blind.finish(SIM, None)["converged"] is False


def refereed(k, targets, distances, *, width=1.0, status=MotionStatus.STATIONARY):
    """A step the testbed scored itself (scored is not control), robots at ``distances`` (N,)
    from their f-weighted centroids: ∇_i H = (2/w²) r_i (C̃_i − x_i) with r_i = 0.1."""
    rec = record(k, targets, status=status)
    rates = np.full(N, 0.1)
    grad = np.zeros((N, 2))
    grad[:, 1] = 2.0 / width**2 * rates * np.asarray(distances)
    rec.scored = SimpleNamespace(
        **vars(rec.scored), coverage=SimpleNamespace(rates=rates, grad_coverage=grad)
    )
    rec.control = SimpleNamespace()  # the controller's own account is another object
    return rec


def test_a_refereed_still_robot_at_its_centroid_is_settled_one_away_is_not():
    """Refereed zero steps: still robots within settle_m of their weighted centroid count as
    free (the team converges at its first still window); one robot 1.5 settle_m away keeps
    the run unconverged; without a sensing width the old rule (still = not free) holds."""
    still = arrive_at(0, steps=40)
    settle = 1e-3
    near = np.array([0.0, 0.4, 1.0]) * settle
    far = np.array([0.0, 0.4, 1.5]) * settle
    for distances, converged in ((near, True), (far, False)):
        conv = Converged(10, 1e-5, sensing_width_m=0.7, settle_m=settle)
        conv.start(SIM)
        for k, t in enumerate(still):
            conv.on_step(refereed(k, t, distances, width=0.7))
        out = conv.finish(SIM, None)
        assert out["converged"] is converged
        if converged:
            assert out["convergence_time_s"] == pytest.approx(DT)
    blind = Converged(10, 1e-5)
    blind.start(SIM)
    for k, t in enumerate(still):
        blind.on_step(refereed(k, t, near))
    assert blind.finish(SIM, None)["converged"] is False
    # Algorithm 1's own STATIONARY (a self-scored step) stays frozen, even at the centroid
    own = Converged(10, 1e-5, sensing_width_m=1.0, settle_m=settle)
    own.start(SIM)
    for k, t in enumerate(still):
        rec = refereed(k, t, near)
        rec.control = rec.scored
        own.on_step(rec)
    assert own.finish(SIM, None)["converged"] is False


def test_settle_distance_from_scenario_and_bad_values():
    """settle_m = window × step + 3σ; the sensing width is the scenario's; bad values name
    the field."""
    from covcomm.scenario import apply_overrides, load_scenario

    s = apply_overrides(load_scenario("paper-fast"), ["localization.noise_std_m=0.001"])
    c = Converged.from_scenario(s)
    assert c.settle_m == pytest.approx(c.window * c.step_m + 3e-3)
    assert c.sensing_width_m == s.sensing().width_m
    with pytest.raises(ValueError, match="settle_m=-1"):
        Converged(10, 1e-5, settle_m=-1.0)
    with pytest.raises(ValueError, match="sensing_width_m=0"):
        Converged(10, 1e-5, sensing_width_m=0.0)


@pytest.mark.parametrize("width", [0.6, 1.0])
def test_centroid_distances_match_the_weighted_centroid_by_quadrature(width):
    """w² ‖∇_i H‖ / (2 r_i) is ‖C̃_i − x_i‖, C̃_i the f φ-weighted centroid of the Voronoi
    cell, integrated here on a 1 mm grid (paper density, three robots; the grid's cells cut by
    the Voronoi edges leave ~3e-4 of the distance, measured)."""
    from covcomm.arena import Arena
    from covcomm.coverage import evaluate
    from covcomm.density import Sensing, paper_density
    from covcomm.geometry import voronoi
    from covcomm.loop.stop import centroid_distances

    x = np.array([[0.4, 0.5], [1.3, 0.7], [0.9, 1.6]])
    arena, phi, f = Arena.square(2.0), paper_density(), Sensing(width_m=width)
    got = centroid_distances(evaluate(voronoi(x, arena), phi, f), width)
    h = 1e-3
    g = np.arange(h / 2, 2.0, h)
    q = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    owner = np.argmin(((q[:, None] - x[None]) ** 2).sum(-1), axis=1)
    dens = phi(q)
    for i in range(3):
        qi = q[owner == i]
        wgt = f(x[i], qi) * dens[owner == i]
        c = (wgt[:, None] * qi).sum(0) / wgt.sum()
        assert got[i] == pytest.approx(np.linalg.norm(c - x[i]), rel=1e-3)
