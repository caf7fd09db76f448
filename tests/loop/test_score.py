"""Every controller scored by the testbed: the Referee, StatsSink on user commands, verdicts."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from covcomm.cli import main
from covcomm.loop import Simulation
from covcomm.loop.score import Referee, self_scored
from covcomm.run import run_scenario
from covcomm.safety_filter import SafetyFilter
from covcomm.scenario import apply_overrides, load_scenario
from covcomm.sinks.stats import StatsSink
from covcomm.summary import GUARANTEES, verdict


def _sim(name: str = "guarded-fast", *overrides: str) -> Simulation:
    s = apply_overrides(load_scenario(name), ["run.stop_when_converged=false", *overrides])
    sim = Simulation.from_scenario(s, world="kinematic")
    sim.reset()
    return sim


def test_referee_agrees_with_the_paper_controller_on_its_own_step() -> None:
    """At the positions the controller perceived, the testbed's H, r_i and the c_i of the
    controller's routes are the controller's (to round-off)."""
    sim = _sim()
    for _ in range(30):
        record = sim.step()
    out = record.control
    assert record.scored is out and self_scored(sim.controller)
    mine = Referee(sim.scenario).score(record.positions, out.plan.steps, out.targets, out)
    assert mine.coverage.coverage == pytest.approx(out.coverage.coverage, rel=1e-13)
    np.testing.assert_allclose(mine.coverage.rates, out.coverage.rates, rtol=1e-12, atol=0)
    np.testing.assert_allclose(mine.routing.c, out.routing.c, rtol=0, atol=1e-14)


def test_reference_routes_feasible_start_and_isolated_robot() -> None:
    """At the paper's start the routing reference meets every c_i ≥ 0; a robot out of radio
    range of everyone can send nothing, so its c_i is exactly −r_i."""
    s = load_scenario("paper-slow")
    ref = Referee(s)
    x = s.initial_positions()
    zero = np.zeros_like(x)
    scored = ref.score(x, zero, x)
    assert (scored.routing.c >= 0).all()
    assert not scored.plan.moving.any()
    far = x.copy()
    far[0] = [1.95, 1.95]  # > outer_m = 0.6 from every robot and AP
    scored = ref.score(far, zero, far)
    assert scored.routing.c[0] == pytest.approx(-scored.coverage.rates[0], abs=1e-9)
    assert scored.coverage.rates[0] > 0


def test_user_commands_feed_the_statistics_and_the_verdict() -> None:
    sim = _sim("paper-fast")
    stats = StatsSink()
    stats.start(sim)
    u = np.tile([0.05, 0.0], (sim.n_robots, 1))
    for _ in range(120):
        record = sim.step(u)
        assert record.control is None
        stats.on_step(record)
    frag = stats.fragment(sim, sim.world.monitors)
    assert frag["steps"] == 120
    assert frag["coverage"]["final"] > 0 and frag["communication"]["min_constraint"] is not None
    assert frag["mean_stationary_fraction"] == 0.0
    v = verdict(frag, n_robots=sim.n_robots, violation_fraction=0.1)
    assert set(v) == set(GUARANTEES)
    assert v["speed_within_alpha"]["holds"] is True  # 0.05 m/s < α = 0.5
    assert v["coverage_converged"]["holds"] is None
    assert "not tested" in v["coverage_converged"]["says"]


def test_lloyd_run_directory_scored_and_repeatable(tmp_path: Path) -> None:
    s = apply_overrides(load_scenario("paper-fast"), ["controller=lloyd", "trace.enabled=false"])
    a = run_scenario(s, world="kinematic", out_dir=tmp_path / "a", duration_s=0.5, figures=False)
    summary = a.summary
    assert summary["controller"] == "lloyd" and summary["world"] == "kinematic"
    assert set(summary["verdict"]) == set(GUARANTEES)
    assert summary["coverage"]["final"] > summary["coverage"]["initial"]  # Lloyd spreads out
    assert summary["solver"]["qp_failures"] == 0
    # scenario.toml repeats the run: the same world (no --world given), seed and controller.
    assert main(["run", str(tmp_path / "a" / "scenario.toml"), "--out", str(tmp_path / "b"),
                 "--no-figures", "--quiet"]) == 0  # fmt: skip
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert (b["world"], b["controller"]) == ("kinematic", "lloyd")
    with (
        np.load(tmp_path / "a" / "timeseries.npz") as za,
        np.load(tmp_path / "b" / "timeseries.npz") as zb,
    ):
        assert all(np.array_equal(za[k], zb[k]) for k in za.files if k != "t")


def test_a_users_class_by_module_class(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A user's controller that claims a perfect score is scored by the testbed anyway."""
    (tmp_path / "my_team.py").write_text(
        textwrap.dedent(
            """
            import dataclasses
            import numpy as np
            from covcomm.loop import PaperController

            class Boaster(PaperController):
                def plan(self, positions, *, previous, timings=None):
                    out = super().plan(positions, previous=previous, timings=timings)
                    cov = dataclasses.replace(out.coverage, coverage=1e9)
                    return dataclasses.replace(out, coverage=cov)
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "run"
    code = main(["run", "paper-fast", "--world", "kinematic", "--duration", "0.2",
                 "--controller", "my_team:Boaster", "--out", str(out), "--no-figures",
                 "--quiet"])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "my_team:Boaster"
    assert 0 < summary["coverage"]["final"] < summary["coverage"]["phi_mass"]
    assert set(summary["verdict"]) == set(GUARANTEES)


def test_safety_filter_alone_carries_the_multipliers() -> None:
    s = load_scenario("guarded-fast")
    sim = _sim("guarded-fast")
    f = SafetyFilter.from_scenario(s)
    f.reset(s.n_robots)
    moved = 0
    for _ in range(100):
        x = sim.world.positions()
        out = f.step(x, 0.5 * (x - s.arena().centroid))
        moved += int(np.count_nonzero(np.hypot(*out.velocities.T) > 0))
        sim.step(out.velocities)
    assert (f.state.multipliers > 0).any()
    assert moved > 100 * s.n_robots // 2  # without the carry every c_i = −r_i: nobody moves
