"""The message-passing controller in the loop: bit identity with perfect delivery, lost links,
silent and stopped robots, AP outages, delays and asynchronous updates."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_digests import digests_at_x86_v3

from covcomm import Simulation
from covcomm.channel import links
from covcomm.comms import MessageController, MessageKind
from covcomm.routing import ReferenceStatus, solve_reference
from covcomm.scenario import apply_overrides, from_dict, load_scenario
from covcomm.sim import build_world

DIGESTS = Path(__file__).resolve().parents[1] / "data" / "digests.json"


@pytest.mark.parametrize(
    ("name", "world", "steps"),
    [("paper-slow", "kinematic", 200), ("guarded-fast", "kinematic", 200),
     ("guarded-fast", "mujoco", 50)],
)  # fmt: skip
@pytest.mark.parametrize(
    "overrides",
    [
        ["comms.loss=fixed", "comms.loss_probability=0.0", "comms.delay_steps=0"],
        ["traffic.enabled=true"],
    ],
    ids=["loss-0-delay-0", "traffic"],
)
def test_perfect_delivery_is_bit_identical(tmp_path, name, world, steps, overrides):
    """The message controller with loss 0 and delay 0 (or only packet traffic) runs the
    digests of the paper's controller, bit for bit (at numpy's X86_V3 kernels, as the digests:
    tests/covcomm/test_digests.py)."""
    want = json.loads(DIGESTS.read_text())[f"{name}/{world}/{steps}"]
    got = digests_at_x86_v3(name, world, steps, tmp_path / "run", tuple(overrides))
    extra = {"queues"} if "traffic.enabled=true" in overrides else set()
    assert set(got) == set(want) | extra
    assert [k for k in want if got[k] != want[k]] == []


def _sim(overrides, name="guarded-slow", world="kinematic"):
    s = apply_overrides(load_scenario(name), ["run.stop_when_converged=false", *overrides])
    sim = Simulation.from_scenario(s, world)
    sim.reset()
    assert isinstance(sim.controller, MessageController)
    return sim


def test_a_link_losing_everything_leaves_its_receiver_unchanged():
    """With loss "reliability" a pair beyond the channel's outer radius (R = 0: every message
    lost) never changes what the receiver holds of the sender."""
    sim = _sim(["comms.loss=reliability"])
    x0 = sim.world.positions()
    d = np.linalg.norm(x0[:, None] - x0[None], axis=2)
    i, j = np.unravel_index(np.argmax(d), d.shape)  # the two farthest robots
    box = sim.controller
    sim.step()
    inbox = box._inbox
    kinds = (MessageKind.POSITION, MessageKind.MULTIPLIER, MessageKind.ROUTES)
    start = {
        "position": inbox.position[i, j].copy(),
        "multiplier": inbox.multiplier[i, j],
        "routes": inbox.routes[i, j],
        "constraint": inbox.constraint[i, j],
        "stamps": [inbox.sent_at[k][i, j] for k in (*kinds, MessageKind.CONSTRAINT)],
    }
    assert start["stamps"][0] == 0.0 and start["stamps"][-1] == -np.inf
    changed_elsewhere = False
    for _ in range(150):
        rec = sim.step()
        assert np.linalg.norm(rec.positions[i] - rec.positions[j]) > 0.6  # R_ij = 0 all along
        assert rec.control.comms.lost[i, j] == rec.control.comms.sent[i, j] > 0
        assert np.array_equal(inbox.position[i, j], start["position"])
        assert inbox.multiplier[i, j] == start["multiplier"]
        assert inbox.routes[i, j] == start["routes"]
        assert inbox.constraint[i, j] == start["constraint"]
        stamps = [inbox.sent_at[k][i, j] for k in (*kinds, MessageKind.CONSTRAINT)]
        assert stamps == start["stamps"]
        changed_elsewhere |= bool((inbox.sent_at[MessageKind.POSITION][i] > 0).any())
    assert changed_elsewhere  # the receiver does hear other robots


def test_silent_robot_is_excluded_after_stale_after_s_and_never_before():
    s_robot, fail_s, stale = 4, 1.0, 0.25
    sim = _sim([f"faults.robot_failures={s_robot}:silent@{fail_s}", f"comms.stale_after_s={stale}"])
    others = np.delete(np.arange(14), s_robot)
    positions = []
    for _ in range(160):
        rec = sim.step()
        rep = rec.control.comms
        heard = rep.heard.copy()
        # No working robot ever drops another (loss "none"; the silent one hears nothing).
        assert np.delete(np.delete(heard, s_robot, axis=0), s_robot, axis=1).all()
        last_sent = fail_s - 0.01  # its last messages went out at the step before it failed
        if rec.t_s - last_sent <= stale + 1e-9:
            assert heard[others, s_robot].all(), rec.t_s
        else:
            assert not heard[others, s_robot].any(), rec.t_s
            # Its neighbours route and partition around it; it stays where it is.
            to_it = rep.route_dst == s_robot
            assert (rep.route_share[to_it] == 0).all()
            tess = rec.control.tessellation
            assert tess.cell_start[s_robot] == tess.cell_start[s_robot + 1]
        if rec.t_s >= fail_s:
            assert rep.failed[s_robot] == 2
            positions.append(rec.positions[s_robot].copy())
            assert rec.control.plan.steps[s_robot].tolist() == [0.0, 0.0]
    assert np.ptp(np.array(positions), axis=0).max() == 0.0


def test_stopped_robot_stays_and_keeps_talking():
    sim = _sim(["faults.robot_failures=2:stop@0.3"])
    held = None
    for _ in range(80):
        rec = sim.step()
        rep = rec.control.comms
        assert rep.heard.all()
        if rec.t_s >= 0.3:
            held = rec.positions[2] if held is None else held
            assert np.array_equal(rec.positions[2], held)
            assert (rep.route_share[rep.route_src == 2] > 0).any()  # it still forwards
            assert rep.sent[:, 2].sum() > 0 and rep.lost.sum() == 0


def _line_scenario():
    """14 robots in two rows between the APs, each row a chain of R = 1 links."""
    xs = np.linspace(0.3, 1.7, 7)
    pos = [[x, y] for y in (0.85, 1.15) for x in xs]
    base = load_scenario("guarded-slow").to_dict()
    base["robots"] = {"count": 14, "positions": pos}
    base["faults"] = {"ap_outages": "0@0.5-100"}
    base["name"] = "line"
    return from_dict(base)


def test_an_ap_outage_moves_all_routed_flow_to_the_other_ap():
    s = _line_scenario()
    x = s.initial_positions()
    ap = s.access_points()
    lk = links(x, ap, s.channel())
    mc = MessageController.from_scenario(s, build_world(s, "kinematic"))
    mc.reset(14)
    n = 14
    first = mc.plan(x, previous=None)
    r = first.coverage.rates
    # Precondition: routing everything to AP 1 is feasible here.
    keep = lk.dst != n
    from covcomm.channel import Links

    only1 = Links(*(a[keep] for a in (lk.src, lk.dst, lk.distance, lk.reliability,
                                       lk.derivative, lk.unit)), n, 2)  # fmt: skip
    assert solve_reference(only1, r, margin=s.routing.margin).status is ReferenceStatus.OPTIMAL
    before = None
    for k in range(1, 500):  # robots held in place: a static network
        out = mc.plan(x, previous=None)
        rep = out.comms
        to0 = rep.route_dst == n
        t = k * 0.01
        if k == 49:
            before = float(np.sum(rep.route_share[to0]))
        if t > 0.5 + s.comms.stale_after_s + 1e-9:
            assert not rep.route_share[to0].any(), t  # nobody routes to the dead AP
        if t >= 0.5:
            assert rep.dead_aps.tolist() == [True, False]
    assert before > 0.1  # AP 0 carried flow before the outage
    to1 = out.links.dst == n + 1
    into1 = float(np.sum(out.routing.T[to1] * out.links.reliability[to1]))
    assert into1 == pytest.approx(r.sum() + n * s.routing.margin, abs=1e-4)
    assert (out.routing.c > 0).all() and out.routing.c.min() == pytest.approx(0.002, abs=1e-4)


def test_delay_shifts_every_message_by_whole_steps():
    sim = _sim(["comms.delay_steps=3"])
    off = ~np.eye(14, dtype=bool)
    for k in range(12):
        sim.step()
        stamps = sim.controller._inbox.sent_at[MessageKind.POSITION][off]
        want = 0.0 if k < 3 else (k - 3) * 0.01
        np.testing.assert_allclose(stamps, want, atol=1e-12)


def test_asynchronous_updates_every_period_from_random_phases():
    sim = _sim(["comms.update_period_s=0.05"])
    seen = []
    for _ in range(40):
        sim.step()
        seen.append(sim.controller._inbox.sent_at[MessageKind.POSITION][0].copy())
    seen = np.array(seen)  # (steps, senders) as robot 0 holds them
    for j in range(1, 14):
        times = np.unique(seen[:, j])
        times = times[times > 0]
        assert np.allclose(np.diff(times), 0.05, atol=1e-9)  # one update every period
    phases = np.unique(np.round(seen[-1, 1:] % 0.05, 4))
    assert phases.size > 2  # not all in step
