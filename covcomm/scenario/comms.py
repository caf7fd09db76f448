"""Scenario sections of imperfect communication: ``[comms]``, ``[faults]`` and ``[traffic]``.

Their defaults keep today's behaviour bit for bit: every message arrives at once, nothing
fails, no packets are simulated (:func:`comms_active` is False). The fault lists are strings
in a small syntax, documented in :class:`FaultsConfig` (and so in the scenario reference)::

    [faults]
    robot_failures = "3:silent@10, 7:stop@4.5"   # robot 3 goes silent at 10 s, 7 stops at 4.5 s
    ap_outages = "0@5-15"                        # AP 0 receives nothing for 5 <= t < 15 s

which also fits the command line: ``--set faults.ap_outages=0@5-15``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from covcomm.comms.faults import ApOutage, FailureMode, FaultSchedule, RobotFailure
from covcomm.comms.loss import LOSS_KINDS
from covcomm.scenario.sections import _Section
from covcomm.scenario.values import _TOL, ScenarioError, _field, _fmt, _suggest

if TYPE_CHECKING:
    from covcomm.scenario.schema import Scenario

__all__ = [
    "CommsConfig",
    "FaultsConfig",
    "TrafficConfig",
    "check_comms",
    "comms_active",
    "parse_ap_outages",
    "parse_robot_failures",
]

#: Most entries of faults.robot_failures and faults.ap_outages.
MAX_FAULTS = 10_000

_NUM = r"(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_FAILURE = re.compile(rf"^\s*(\d+)\s*:\s*([A-Za-z]+)\s*@\s*({_NUM})\s*$")
_OUTAGE = re.compile(rf"^\s*(\d+)\s*@\s*({_NUM})\s*-\s*({_NUM})\s*$")
_MODES = tuple(m.value for m in FailureMode)


def _entries(text: str) -> list[str]:
    return [] if not text.strip() else text.split(",")


def parse_robot_failures(text: str, *, path: str = "faults.robot_failures") -> tuple:
    """``"3:silent@10, 7:stop@4.5"`` → (RobotFailure, ...), sorted by time then robot.

    Raises
    ------
    ScenarioError
        An entry that is not ``ROBOT:MODE@TIME``, an unknown mode, or a robot failing twice.
    """
    out = []
    entries = _entries(text)
    if len(entries) > MAX_FAULTS:
        raise ScenarioError(f"{path} has {len(entries)} entries, at most {MAX_FAULTS}", path=path)
    for entry in entries:
        m = _FAILURE.match(entry)
        if m is None:
            raise ScenarioError(
                f'{path} entry {_fmt(entry.strip())} must be ROBOT:MODE@TIME_S, e.g. "3:silent@10"',
                path=path,
            )
        mode = m[2].lower()
        if mode not in _MODES:
            raise ScenarioError(
                f"{path} entry {_fmt(entry.strip())}: mode {_fmt(m[2])} must be one of "
                f"{', '.join(_MODES)}{_suggest(mode, _MODES)}",
                path=path,
            )
        out.append(RobotFailure(robot=int(m[1]), at_s=float(m[3]), mode=FailureMode(mode)))
    robots = [f.robot for f in out]
    twice = sorted({r for r in robots if robots.count(r) > 1})
    if twice:
        raise ScenarioError(f"{path}: robot {twice[0]} fails more than once", path=path)
    return tuple(sorted(out, key=lambda f: (f.at_s, f.robot)))


def parse_ap_outages(text: str, *, path: str = "faults.ap_outages") -> tuple:
    """``"0@5-15, 1@20-25"`` → (ApOutage, ...), sorted by start then AP.

    Raises
    ------
    ScenarioError
        An entry that is not ``AP@START_S-END_S``, or one that ends before it starts.
    """
    out = []
    entries = _entries(text)
    if len(entries) > MAX_FAULTS:
        raise ScenarioError(f"{path} has {len(entries)} entries, at most {MAX_FAULTS}", path=path)
    for entry in entries:
        m = _OUTAGE.match(entry)
        if m is None:
            raise ScenarioError(
                f'{path} entry {_fmt(entry.strip())} must be AP@START_S-END_S, e.g. "0@5-15"',
                path=path,
            )
        start, end = float(m[2]), float(m[3])
        if not end > start:
            raise ScenarioError(
                f"{path} entry {_fmt(entry.strip())} must end after it starts", path=path
            )
        out.append(ApOutage(ap=int(m[1]), start_s=start, end_s=end))
    return tuple(sorted(out, key=lambda o: (o.start_s, o.ap)))


@dataclass(frozen=True, kw_only=True)
class CommsConfig(_Section):
    """``[comms]`` — the messages the robots exchange: loss, delay, asynchrony, staleness.

    Each robot acts on what it last received from its neighbours: their positions (its
    Voronoi cell), their multipliers λ_j and routes T_ji (its routing step), their constraints
    c_j (the guarded protection). Every message between two robots, and each AP's beacon (an
    AP that is alive), is delivered or lost independently; see ``docs/communication.md``.

    Attributes
    ----------
    loss : {"none", "reliability", "fixed"}
        "none": every message arrives (the paper's idealisation). "reliability": a message
        from i to j is lost with probability 1 − R(d_ij) (eq. 58, d_ij the true distance when
        it is sent; none arrives beyond channel.outer_m). "fixed": lost with probability
        loss_probability, at any distance. Default "none".
    loss_probability : float
        Loss probability of "fixed", 0 <= p <= 1. Default 0.
    burst_start_probability : float
        Bursty loss, a two-state Gilbert–Elliott chain per directed link stepped once per
        control period: probability of going from the good state (the loss model above) to
        the bad one, 0 <= p <= 1. Default 0 (no bursts).
    burst_end_probability : float
        Probability of leaving the bad state per control period, 0 < p <= 1 (mean burst
        1/p periods). Default 0.1.
    burst_loss_probability : float
        Loss probability in the bad state, 0 <= p <= 1. Default 1.
    delay_steps : int
        Every message arrives this many control periods after it is sent, 0 to 1000.
        Default 0.
    update_period_s : float, s
        Each robot sends its messages only at its own update instants, every
        update_period_s from a random phase (stream "comms_phase"); it still computes every
        control period on what it last received. 0 or at most one control period: every
        period. At most 1000 s. Default 0.
    stale_after_s : float, s
        A robot treats a neighbour (or an AP) whose last message of a kind is older than this
        as absent for what that kind carries. Must exceed delay_steps control periods and
        update_period_s; at most 1e6 s. Default 0.25.
    dual_damping : bool
        A remedy beyond the paper: robot i divides its dual step by 1 + a_i/Δt, a_i the age
        of the oldest multiplier it routes on (no effect when every message is fresh).
        Default false.
    """

    SECTION: ClassVar[str] = "comms"
    loss: str = _field("none", "str")
    loss_probability: float = _field(0.0, "float")
    burst_start_probability: float = _field(0.0, "float")
    burst_end_probability: float = _field(0.1, "float")
    burst_loss_probability: float = _field(1.0, "float")
    delay_steps: int = _field(0, "int")
    update_period_s: float = _field(0.0, "float")
    stale_after_s: float = _field(0.25, "float")
    dual_damping: bool = _field(False, "bool")

    def _validate(self) -> None:
        if self.loss not in LOSS_KINDS:
            hint = _suggest(self.loss, LOSS_KINDS)
            self._require("loss", False, f"must be one of {', '.join(LOSS_KINDS)}{hint}")
        for name in ("loss_probability", "burst_start_probability", "burst_loss_probability"):
            self._require(name, 0.0 <= getattr(self, name) <= 1.0, "must be in [0, 1]")
        self._require(
            "burst_end_probability", 0.0 < self.burst_end_probability <= 1.0, "must be in (0, 1]"
        )
        self._require("delay_steps", 0 <= self.delay_steps <= 1000, "must be in [0, 1000]")
        self._require(
            "update_period_s", 0.0 <= self.update_period_s <= 1000.0, "must be in [0, 1000] s"
        )
        self._require("stale_after_s", 0.0 < self.stale_after_s <= 1e6, "must be in (0, 1e6] s")

    @property
    def perfect(self) -> bool:
        """Every message arrives at once, every period (the paper's idealisation)."""
        return (
            self.loss == "none"
            and self.burst_start_probability == 0.0
            and self.delay_steps == 0
            and self.update_period_s == 0.0
        )


@dataclass(frozen=True, kw_only=True)
class FaultsConfig(_Section):
    """``[faults]`` — robot failures and AP outages over time.

    Attributes
    ----------
    robot_failures : str
        Comma-separated ``ROBOT:MODE@TIME_S`` entries, e.g. ``"3:silent@10, 7:stop@4.5"``: from
        t >= TIME_S robot ROBOT (0-based, < robots.count, each at most once) stays where it is.
        Mode "stop": it keeps sensing, talking and forwarding data. Mode "silent": it is only
        a physical obstacle — it sends nothing, forwards nothing (its queued packets are
        lost), senses nothing; its neighbours notice only by comms.stale_after_s. Default
        "" (none).
    ap_outages : str
        Comma-separated ``AP@START_S-END_S`` entries, e.g. ``"0@5-15"``: for START_S <= t <
        END_S access point AP (0-based) receives nothing and sends no beacon; robots notice by
        comms.stale_after_s. Default "" (none).
    """

    SECTION: ClassVar[str] = "faults"
    robot_failures: str = _field("", "str")
    ap_outages: str = _field("", "str")

    def _validate(self) -> None:
        self.schedule()

    def schedule(self) -> FaultSchedule:
        """The parsed :class:`~covcomm.comms.faults.FaultSchedule` (robot and AP indices not
        yet checked against the team; :func:`check_comms` does)."""
        return self._built(
            lambda: FaultSchedule(
                failures=parse_robot_failures(self.robot_failures),
                outages=parse_ap_outages(self.ap_outages),
            )
        )

    @property
    def any(self) -> bool:
        """Any failure or outage at all."""
        s = self.schedule()
        return bool(s.failures or s.outages)


@dataclass(frozen=True, kw_only=True)
class TrafficConfig(_Section):
    """``[traffic]`` — packet-level data traffic: the data the routes actually carry.

    Each robot generates packets as a Poisson process of rate link_rate_hz · r_i (r_i of
    eq. 5 is in units of a link's capacity) and keeps them in a FIFO queue; in each of the
    link_rate_hz · Δt transmission slots of a control period it sends its head packet to j
    with probability T_ij, received with probability R_ij (eq. 58, true distance; a failed
    robot or a dead AP receives nothing; an unreceived packet stays queued). APs absorb
    packets. Draws from the stream "traffic". The message-passing controller moves the packets
    of ``paper`` and ``guarded``; the loop moves those of every other controller on the routes
    their steps are scored with (:mod:`covcomm.loop.traffic`).

    Attributes
    ----------
    enabled : bool
        Simulate the packets (summary ``traffic``, timeseries ``queues``), whatever the
        controller: on the routes it chose, or, for one that routes nothing (``lloyd``), on
        the routes of the testbed's routing reference, those its c_i are scored with.
        Default false.
    link_rate_hz : float, Hz
        Packets per second a link carries at T_ij R_ij = 1, the unit of the rates r_i;
        link_rate_hz · motion.control_period_s must be a whole number of slots, 1 to 10000.
        Default 1000.
    """

    SECTION: ClassVar[str] = "traffic"
    enabled: bool = _field(False, "bool")
    link_rate_hz: float = _field(1000.0, "float")

    def _validate(self) -> None:
        self._positive("link_rate_hz")


def comms_active(scenario: Scenario) -> bool:
    """True when the scenario needs the message-passing controller: imperfect messages,
    faults or packet traffic (else the paper's controller runs, bit for bit as before)."""
    return not scenario.comms.perfect or scenario.faults.any or scenario.traffic.enabled


def check_comms(scenario: Scenario) -> None:
    """The checks of ``[comms]``, ``[faults]`` and ``[traffic]`` against the rest.

    Raises
    ------
    ScenarioError
        Staleness no longer than the delay or the update period, a fault naming a robot or
        AP that does not exist, or a traffic slot count that is not a whole number.
    """
    c, dt = scenario.comms, scenario.motion.control_period_s
    delay = c.delay_steps * dt
    if not c.stale_after_s > delay * (1 + _TOL):
        raise ScenarioError(
            f"comms.stale_after_s={_fmt(c.stale_after_s)} must exceed comms.delay_steps × "
            f"motion.control_period_s = {delay:.6g} s (every message would arrive stale)",
            path="comms.stale_after_s",
        )
    if not c.stale_after_s > c.update_period_s * (1 + _TOL):
        raise ScenarioError(
            f"comms.stale_after_s={_fmt(c.stale_after_s)} must exceed "
            f"comms.update_period_s={_fmt(c.update_period_s)} (neighbours would be dropped "
            "between their updates)",
            path="comms.stale_after_s",
        )
    schedule = scenario.faults.schedule()
    n, k = scenario.n_robots, scenario.n_access_points
    for f in schedule.failures:
        if f.robot >= n:
            raise ScenarioError(
                f"faults.robot_failures names robot {f.robot}, robots.count={n}",
                path="faults.robot_failures",
            )
    for o in schedule.outages:
        if o.ap >= k:
            raise ScenarioError(
                f"faults.ap_outages names AP {o.ap}, the scenario has {k} access points",
                path="faults.ap_outages",
            )
    slots = scenario.traffic.link_rate_hz * dt
    if abs(slots - round(slots)) > 1e-6 * max(slots, 1.0) or not 1 <= round(slots) <= 10_000:
        raise ScenarioError(
            f"traffic.link_rate_hz={_fmt(scenario.traffic.link_rate_hz)} × "
            f"motion.control_period_s={_fmt(dt)} = {slots:.6g} must be a whole number of "
            "transmission slots, 1 to 10000",
            path="traffic.link_rate_hz",
        )
