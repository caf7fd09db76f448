"""The paper's simulation (section 6) in the kinematic world: the four built-in scenarios.

Each scenario runs once per module at its built-in duration (guarded ones stop when converged).
Bounds below were derived from measured runs (``python benchmarks/paper_claims.py``) and carry
a stated margin; the safety and trust-region checks are exact up to round-off.
"""

from pathlib import Path

import numpy as np
import pytest

from covcomm.run import run_scenario
from covcomm.scenario import apply_overrides, load_scenario

NAMES = ("paper-slow", "paper-fast", "guarded-slow", "guarded-fast")

#: Max violation after the first step at which all robots were feasible (guarded). The
#: closed loop is chaotic (Algorithm 1's c_i ≥ 0 test amplifies round-off), so the bound comes
#: from the spread over starts jittered by 1e-9 m (6 runs each): 7.3e-4 … 2.7e-3 (slow),
#: 1.9e-3 … 7.4e-3 (fast); bound ≈ 1.7× the largest.
GUARDED_VIOLATION_BOUND = {"guarded-slow": 5e-3, "guarded-fast": 1.2e-2}
#: Faithful runs are never all feasible at once; max violation after the first second —
#: measured 2.7e-4 … 3.5e-4 (slow) and 1.2e-3 … 1.55e-3 (fast) over 4 jittered starts;
#: bound = 2× the largest.
FAITHFUL_VIOLATION_BOUND = {"paper-slow": 7e-4, "paper-fast": 3e-3}
#: H may dip while all robots are feasible: robots move simultaneously, each assuming the
#: others still, a coupling of order σ². Measured dips: up to 0.034 σ² (slow), 0.020 σ² (fast).
MONOTONE_TOL_SIGMA2 = 0.1


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = {}
    for name in NAMES:
        scenario = apply_overrides(load_scenario(name), ["trace.enabled=false"])
        d: Path = tmp_path_factory.mktemp(name)
        res = run_scenario(scenario, world="kinematic", out_dir=d / "run", figures=False)
        with np.load(d / "run" / "timeseries.npz") as z:
            series = {k: z[k] for k in z.files}
        out[name] = (scenario, res.summary, series)
    return out


@pytest.mark.parametrize("name", NAMES)
def test_no_robot_ever_leaves_its_safe_cell(runs: dict, name: str) -> None:
    scenario, summary, ts = runs[name]
    rho = scenario.motion.safety_margin_m
    x = np.concatenate([ts["positions"], ts["targets"][-1:]], axis=0)  # every x(t_k)
    d = np.linalg.norm(x[:, :, None] - x[:, None, :], axis=-1)
    d[:, np.arange(x.shape[1]), np.arange(x.shape[1])] = np.inf
    assert d.min() >= 2 * rho - 1e-9
    arena = scenario.arena()
    assert arena.wall_distance(x.reshape(-1, 2)).min() >= rho - 1e-9
    ap = scenario.access_points()
    assert np.linalg.norm(x[:, :, None] - ap[None, None], axis=-1).min() >= (
        scenario.motion.ap_keepout_m - 1e-9
    )
    assert summary["safety"]["contacts"] == {"robot_robot": 0, "robot_wall": 0, "robot_ap": 0}
    assert not ts["outside_safe"].any()
    assert summary["solver"]["robots_stuck_over_0p5s"] == 0


@pytest.mark.parametrize("name", NAMES)
def test_steps_stay_in_the_trust_region(runs: dict, name: str) -> None:
    scenario, _, ts = runs[name]
    sigma = scenario.motion.trust_region_m
    x = np.concatenate([ts["positions"], ts["targets"][-1:]], axis=0)
    step = np.linalg.norm(np.diff(x, axis=0), axis=-1)
    assert step.max() <= sigma * (1 + 1e-12)
    # the kinematic world applies u = δ/Δt exactly: speed ≤ α
    assert step.max() / scenario.motion.control_period_s <= scenario.motion.speed_mps * (1 + 1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_coverage_does_not_decrease_beyond_the_coupling_term(runs: dict, name: str) -> None:
    scenario, _, ts = runs[name]
    sigma = scenario.motion.trust_region_m
    dh = np.diff(ts["coverage"])
    feasible = (ts["constraint"][:-1] >= 0).all(axis=1)
    tol = MONOTONE_TOL_SIGMA2 * sigma**2
    assert dh.min() >= -tol  # over the whole run, not only while feasible
    if feasible.any():
        assert dh[feasible].min() >= -tol


def test_guarded_runs_converge_and_fast_sooner(runs: dict) -> None:
    slow, fast = runs["guarded-slow"][1], runs["guarded-fast"][1]
    assert slow["converged"] and fast["converged"]
    assert fast["convergence_time_s"] < slow["convergence_time_s"]
    assert fast["coverage"]["t999_s"] < slow["coverage"]["t999_s"]


@pytest.mark.parametrize("name", ["guarded-slow", "guarded-fast"])
def test_guarded_violation_bound_after_feasibility(runs: dict, name: str) -> None:
    com = runs[name][1]["communication"]
    assert com["first_feasible_s"] is not None and com["first_feasible_s"] < 1.0
    assert com["max_violation_after_feasible"] <= GUARDED_VIOLATION_BOUND[name]


@pytest.mark.parametrize("name", ["paper-slow", "paper-fast"])
def test_faithful_runs_freeze_and_stay_near_feasibility(runs: dict, name: str) -> None:
    scenario, summary, ts = runs[name]
    k1 = int(round(1.0 / scenario.motion.control_period_s))
    assert max(0.0, -ts["constraint"][k1:].min()) <= FAITHFUL_VIOLATION_BOUND[name]
    # c_i hovers at 0 from below: never all feasible at once, robots stationary most of the time
    assert summary["communication"]["first_feasible_s"] is None
    assert summary["mean_stationary_fraction"] > 0.9
    assert not summary["converged"]


def test_larger_trust_region_gives_larger_violation(runs: dict) -> None:
    """Paper claim 1 (Fig. 3): larger σ, α ⇒ larger violation."""

    def after_1s(name: str) -> float:
        scenario, _, ts = runs[name]
        return float(-ts["constraint"][int(1.0 / scenario.motion.control_period_s) :].min())

    # Faithful runs: robust over jittered starts (slow ≤ 3.5e-4 < 1.2e-3 ≤ fast). Guarded runs
    # follow the claim on the median only (2.4e-3 vs 3.7e-3), not run by run, so it is not
    # asserted for them.
    assert after_1s("paper-fast") > 2 * after_1s("paper-slow")


def test_guarded_beats_faithful_on_stationarity_and_coverage(runs: dict) -> None:
    for speed in ("slow", "fast"):
        paper, guarded = runs[f"paper-{speed}"][1], runs[f"guarded-{speed}"][1]
        assert guarded["mean_stationary_fraction"] < 0.2 * paper["mean_stationary_fraction"]
        assert guarded["coverage"]["final_ratio"] >= paper["coverage"]["final_ratio"]
        assert guarded["coverage"]["final_ratio"] > 0.95


def test_rates_are_higher_near_the_sources(runs: dict) -> None:
    """Paper claim 2 (Fig. 4): the robots nearest the density's peak generate the most."""
    scenario, _, ts = runs["guarded-slow"]
    x, r = ts["positions"][-1], ts["rates"][-1]
    peak = np.asarray(scenario.density.means)[0]  # (2, 2): the heavier, narrower source
    nearest = np.argsort(np.linalg.norm(x - peak, axis=1))[:3]
    assert r[nearest].mean() > r.mean()


def test_multi_hop_routing_is_needed(runs: dict) -> None:
    """Paper claim 5 (Fig. 2): at the end some robots have no direct link to any AP."""
    scenario, _, ts = runs["guarded-slow"]
    x, ap = ts["positions"][-1], scenario.access_points()
    direct = (np.linalg.norm(x[:, None] - ap[None], axis=-1) < scenario.channel.outer_m).any(1)
    assert not direct.all()


def test_same_seed_same_trajectory(tmp_path: Path) -> None:
    s = apply_overrides(load_scenario("guarded-fast"), ["trace.enabled=false"])
    a = run_scenario(s, world="kinematic", out_dir=tmp_path / "a", duration_s=1.0, figures=False)
    b = run_scenario(s, world="kinematic", out_dir=tmp_path / "b", duration_s=1.0, figures=False)
    with np.load(a.out_dir / "timeseries.npz") as za, np.load(b.out_dir / "timeseries.npz") as zb:
        assert za.files == zb.files
        for k in za.files:
            np.testing.assert_array_equal(za[k], zb[k], err_msg=k)
