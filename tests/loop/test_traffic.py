"""The testbed's packets for controllers that carry none (covcomm/loop/traffic.py): they follow
the scored routes, are conserved exactly, and are counted as the message-passing controller
counts its own."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from covcomm import Simulation
from covcomm.loop.traffic import ScoredTraffic, carries_traffic
from covcomm.run import run_scenario
from covcomm.scenario import apply_overrides, load_scenario


def _scenario(controller: str, *more: str):
    return apply_overrides(
        load_scenario("paper-fast"),
        [
            f"controller={controller}",
            "traffic.enabled=true",
            "run.stop_when_converged=false",
            *more,
        ],
    )


def _held_by_origin(queues, n):
    held = np.zeros(n, dtype=np.int64)
    for queue in queues._queues:
        for origin, _ in queue:
            held[origin] += 1
    return held


@pytest.mark.parametrize("controller", ["lloyd", "lloyd-filtered"])
def test_a_controller_without_packets_delivers_on_its_scored_routes(controller):
    """Every step's packets ride the routes the step is scored with (the routing reference's
    for Lloyd, the filter's own for lloyd-filtered), generated = delivered + queued exactly
    (nothing is lost without faults), and packets reach the APs."""
    sim = Simulation.from_scenario(_scenario(controller), "kinematic")
    sim.reset()
    for _ in range(60):
        rec = sim.step()
        rep = rec.scored.comms
        tr = rep.traffic
        np.testing.assert_array_equal(rep.route_src, rec.scored.links.src)
        np.testing.assert_array_equal(rep.route_share, np.clip(rec.scored.routing.T, 0, 1))
        np.testing.assert_array_equal(rep.believed_constraint, rec.scored.routing.c)
        assert int(rep.sent.sum()) == 0 and int(rep.lost.sum()) == 0
        held = _held_by_origin(sim.traffic.queues, 14)
        np.testing.assert_array_equal(tr.generated, tr.delivered + held)
        np.testing.assert_array_equal(tr.queues, sim.traffic.queues.lengths())
        assert int(tr.lost.sum()) == 0
    assert tr.delivered.sum() > 0.5 * tr.generated.sum() > 0
    assert (tr.delivered > 0).all()  # every robot's data reached an AP


def test_the_testbed_counts_packets_as_the_message_controller_does():
    """The paper's controller with traffic runs its own queues (the message-passing
    controller); the testbed's queues, given the same scored steps, count the same packets to
    the last one: delivered data is measured alike whichever moves them."""
    sim = Simulation.from_scenario(_scenario("paper"), "kinematic")
    sim.reset()
    mine = ScoredTraffic(sim.scenario)
    mine.reset(14)
    for _ in range(80):
        rec = sim.step()
        theirs = rec.scored.comms.traffic
        assert carries_traffic(rec.scored)
        bare = dataclasses.replace(rec.scored, comms=None)
        assert not carries_traffic(bare)
        ours = mine.advance(rec.t_s, bare).comms.traffic
        for field in ("generated", "delivered", "queues", "lost", "max_queue"):
            np.testing.assert_array_equal(getattr(ours, field), getattr(theirs, field))
        np.testing.assert_allclose(ours.delay_sum_s, theirs.delay_sum_s, rtol=0, atol=1e-12)
    assert theirs.delivered.sum() > 0


def test_a_users_command_is_given_traffic_too():
    """Simulation.step(u): robots held still at a routable start deliver their data; the
    scored account carries the packets; a route with NaN shares carries nothing."""
    sim = Simulation.from_scenario(_scenario("paper"), "kinematic")
    sim.reset()
    for _ in range(40):
        rec = sim.step(np.zeros((14, 2)))
    tr = rec.scored.comms.traffic
    assert rec.control is None and tr.delivered.sum() > 0
    np.testing.assert_array_equal(
        tr.generated, tr.delivered + _held_by_origin(sim.traffic.queues, 14)
    )
    q = ScoredTraffic(sim.scenario)
    q.reset(14)
    nan = dataclasses.replace(
        rec.scored,
        comms=None,
        routing=dataclasses.replace(
            rec.scored.routing, T=np.full_like(rec.scored.routing.T, np.nan)
        ),
    )
    for k in range(20):
        after = q.advance(k * 0.01, nan).comms.traffic
    assert after.delivered.sum() == 0 and after.queues.sum() == after.generated.sum() > 0


def test_refuses_to_advance_before_reset():
    with pytest.raises(RuntimeError, match=r"reset\(\) the traffic before advance\(\)"):
        ScoredTraffic(_scenario("lloyd")).advance(0.0, None)


def test_a_lloyd_run_directory_reports_its_traffic(tmp_path):
    """`covcomm run … --controller lloyd` with traffic: the summary's traffic and the
    time series' queues (this run failed on a missing comms report before)."""
    s = _scenario("lloyd")
    run_scenario(s, world="kinematic", out_dir=tmp_path / "run", duration_s=0.3, figures=False)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    tr = summary["traffic"]
    assert summary["status"] == "complete"
    assert tr["generated"] == tr["delivered"] + tr["queued"] + tr["lost"]
    assert tr["delivered"] > 0 and 0 < tr["delivered_fraction"] <= 1
    assert summary["comms"]["messages_sent"] == 0
    with np.load(tmp_path / "run" / "timeseries.npz") as ts:
        assert ts["queues"].shape == (30, 14)
        assert ts["queues"][-1].sum() == tr["queued"]
