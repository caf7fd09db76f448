"""``robust``: the guarded controller with eight mechanisms that hold its guarantees run by run.

The inner controller is the ``guarded`` one (Algorithm 1 with the routing margin, neighbour
protection, recovery, braking, latency and localisation margins; the message-passing one when
the scenario's communication is imperfect). Around it, beyond the paper:

1. **Speed governor** (:class:`SpeedGovernor`). The measured point speed of a differential drive
   overshoots its command: the tyres slip sideways when the command turns and the chassis
   lurches after braking (:mod:`covcomm.sim.calibration`), so commands ≤ α do not keep the point
   ≤ α. If the point-velocity response to a command step overshoots by M (measured on the
   scenario's own robot model at the speeds it will run), a second-order response's worst
   overshoot to *any* command sequence bounded by s is the ℓ¹ norm of its impulse response,
   ``(1 + M) / (1 − M)`` times s (the step response's extrema are 1 + M, 1 − M², 1 + M³, …, and
   the lobes of the impulse response sum to (1 + M)(1 + M + M² + …)). So every step is scaled
   to at most ``α_plan Δt`` with α_plan = α / (1 + κ), ``κ = 2M / (1 − M)``. Scaling a step
   δ by s ∈ [0, 1] keeps every constraint of the motion QP that δ met (the safe cell, the AP
   keep-outs and the trust region are convex and contain the current position; the linearised
   routing rows c + gᵀδ ≥ 0 hold for sδ when c ≥ 0). The braking margin is computed for the
   largest speed measured over the interval, not the speed at its end.
2. **Multipliers that cannot wind up** (:func:`saturation_cap`, :class:`MultiplierCap`).
   Robot i's multiplier grows while c_i < m, but past a point raising it changes no route:
   its time all on its most reliable link and no neighbour routing into it
   (:func:`saturation_bound`, λ̄_i, from its own links and its neighbours' multipliers).
   Every step, each λ_i above λ̄_i is lowered to it; the routes of this step are unchanged
   (the argument in :func:`saturation_cap`, which also guards the rounding), and a stuck
   robot's λ stops where it is needed (a fixed cap clipped robots that
   did need more — recorded, a restoration warm start on a 55-robot team needed λ* up to
   6287 — and robots clipped to the same value route nothing to each other). Robots that
   compete for one relay can still raise each other's bounds; for them λ_i stays in
   [0, λ_max], ``λ_max = 2wN / R_floor``, the λ at which a route of at most N hops whose
   links all have R ≥ R_floor saturates (T_ij = 1 on every hop, multipliers falling by
   2w/R_floor a hop) — λ reached 1e4–1e5 in audited runs, where a relay at the edge of radio
   range kept c_i < 0.
3. **Feasibility restoration** (:class:`FeasibilityRestoration`). A robot whose c_i < 0 has
   persisted (after the start transient) triggers the centralised reference
   (:func:`covcomm.routing.solve_reference`) at the current positions. If a routing meeting
   every c_i ≥ m exists, the dual iteration is stuck, and the multipliers are set to the
   reference's λ*. If none exists, the multipliers are set once an episode at the λ* of the
   needs less their least shortfall (so a routable robot is served), and each unroutable
   robot steps toward the first hop of its most reliable path to an AP (shortest path in
   −log R; the nearest AP when it has none), which raises the reliability of its outflow
   link (R is non-increasing in the distance), inside its safe cell and AP keep-outs (so
   collision avoidance holds as for Algorithm 1's steps), until c_i ≥ m. *Termination*: the
   total shortfall Σ s_i of the least-shortfall problem is measured at every check; relaying
   starts or goes on only when it is at least ``progress`` below its level at the last
   relaying check (a feasible network resets the level), so the relaying checks of one
   infeasible episode have strictly falling shortfalls, at most Σ s_i(0) / progress of them
   — the network becomes feasible, or relaying stops. A robot relaying brought to c_i ≥ m
   then takes no step away from its first hop (:func:`hold`).
4. **Braking reserve on the routing capacity** (:class:`BrakingReserve`,
   :func:`capacity_rows`). Algorithm 1 stops a robot once c_i < 0, but a robot moving at v
   still covers v²/2a + τv after that. While its outgoing link has unused time the routing
   answers a falling R by raising T, so c_i stays at the margin; once the link is saturated
   (T_ij → 1) c_i falls with R, the robot is stopped from full speed and coasts past c_i = 0
   (5–25 mm measured, 2–5 × the bound). What bounds c_i is the capacity slack κ_i (c_i with all
   of robot i's time on its most reliable links, each carrying what the nodes beyond it can
   pass on, :func:`path_capacity`): every step that lowers a κ_i, robot i's own or a
   neighbour's (a sender's, the far end of a link it uses, a robot on the path beyond), is
   scaled by the largest s ∈ [0, 1] leaving, after the step, the κ that stopping from the
   step's speed uses:
   κ⁺/m + s gᵀδ − |gᵀδ̂| b(s‖δ‖/Δt) ≥ 0, b(v) = v²/2a′ + τv, a′ half the braking deceleration
   (a profile the robot can follow), m the number of steps lowering the same κ_i (they share
   it); the stop is from the larger of the step's speed and the speed the robot has reached
   (which lags a cut plan). The robot slows as √κ on its way to saturation instead of
   stopping from full speed at c_i = 0; far from saturation nothing changes (c_i's own slack,
   which the routing refills every step, is not what the reserve watches). Scaling keeps
   every constraint δ met. A robot stops along the worse of its step's direction and its
   velocity's (a turning differential drive keeps going where it went).
5. **Route repair** (:class:`RepairRouter`, :func:`repair_routes`). The dual iteration
   (eq. 17–18) moves each multiplier by a bounded step, so the routes lag the motion: a relay
   whose outflow link weakens waits several steps for its λ to rise while its c_i < 0. After
   the dual iterations, every short robot (c_i < m) sends its deficit along the most reliable
   path over links whose senders have time left, to an AP or a robot with surplus, as much
   as that path carries; a short robot out of time moves time from its weakest links to the
   path's first link. No robot on the way ends below m or spends more than all its time, so
   the routes returned are feasible wherever the network's spare capacity allows; the
   multipliers are the dual iteration's, untouched. Before the repair, *admission*
   (:func:`admit_inflow`): a short relay out of time — which no path can relieve — has its
   senders take back the flow it cannot pass on, each as far as it stays better off than the
   relay (its freed time to its other used links), so a sender moving onto a strengthening
   link into such a relay leaves its deficit where the dual iteration can see it, and the
   worst c_i of a step never falls by it. With imperfect messages the
   message-passing controller does the one-hop form on each robot's own view
   (``MessageController(repair=True)``).
6. **Latency** (:func:`delay_gain`, :meth:`RobustController._uncertain_routes`). A delay of d
   control periods makes the QP's Newton step (loop gain 1) oscillate; coverage steps are cut
   to 1/(1 + 2d) of their Newton step, stable for every d with a gain margin ≥ 2. The routes
   are repaired once more to c_i ≥ m + u_i, u_i the most the robots' position error (τv + kσ:
   the latency's motion and the localisation margin) can cost c_i through R′, on the links at
   the positions the robots were seen at, not the predicted ones (:func:`routes_at`): the
   step's routes carry the data from t_k on, while the team is still where it was seen.
7. **Deadband under localisation noise** (:meth:`RobustController._deadband`). A robot whose
   Newton step is below 6σ stops and moves again once it exceeds 12σ: at its optimum its step
   is the noise's, so it never stood still.
8. **Calibrated braking** (:func:`calibrated_stopping`, in a world with inertia). The braking
   margin v²/2a is the stop of a chassis braking in a straight line; the look-ahead point of
   a robot moving across its heading (it spins to move its point) or on a slippery floor
   stops later (from rest at 0.34 m/s across the heading: 17.5 mm where v²/2a = 11.7 mm). The
   margins add τ_b v, τ_b the smallest lag with v²/2a + τ_b v ≥ every stop measured on the
   scenario's robot model (:func:`covcomm.sim.calibration.stopping_distance`), and are
   computed for max(v, min(v + a_lead Δt, u)), u the speed of the robot's last command (at
   most α) and a_lead the largest measured rise of the point speed over one period: the
   margin at t_k must hold the robot's stop from t_(k+1), where a robot accelerating towards
   its command is faster; a robot sent to stand keeps the speed it has (a margin for a speed
   it will not reach would move its braking boundary as it settles). The braking reserve
   (mechanism 4) stops from the larger of the step's speed and the measured one already.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from covcomm.channel import links as channel_links
from covcomm.loop.controller import Controller, PaperController
from covcomm.motion import MotionPlan, MotionStatus
from covcomm.routing import (
    DualRouter,
    ReferenceStatus,
    RoutingResult,
    RoutingStatus,
    constraint,
    primal,
    solve_reference,
)
from covcomm.teams import register

if TYPE_CHECKING:
    from covcomm.channel import Channel, Links
    from covcomm.geometry import SafeCells
    from covcomm.network import ControlStep
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World, WorldStepReport

__all__ = [
    "BrakingReserve",
    "FeasibilityRestoration",
    "MultiplierCap",
    "RobustController",
    "RobustOptions",
    "RepairRouter",
    "SpeedGovernor",
    "admit_inflow",
    "calibrated_kappa",
    "delay_gain",
    "capacity_rows",
    "path_capacity",
    "first_hops",
    "hold",
    "kappa_from_overshoot",
    "newton_lengths",
    "routes_at",
    "repair_routes",
    "robust_scenario",
    "safe_fraction",
    "saturation_bound",
    "saturation_cap",
    "with_repair",
]


def kappa_from_overshoot(overshoot: float) -> float:
    """κ = 2M / (1 − M): a second-order response's worst overshoot over any bounded sequence.

    Parameters
    ----------
    overshoot : float
        M ∈ [0, 1), the relative overshoot of the step response.

    Examples
    --------
    A step overshoot of 1/2 allows three times the bound over a worst sequence:

    >>> kappa_from_overshoot(0.5)
    2.0
    """
    m = float(overshoot)
    if not (np.isfinite(m) and 0.0 <= m < 1.0):
        raise ValueError(f"overshoot={overshoot} must be in [0, 1)")
    return 2.0 * m / (1.0 - m)


@dataclass(frozen=True, kw_only=True)
class RobustOptions:
    """The mechanisms' settings.

    Attributes
    ----------
    kappa : float or None
        Planning margin κ ≥ 0 of the speed governor; None: from the world (0 in a world that
        tracks exactly, else calibrated, :func:`covcomm.sim.calibration.speed_overshoot`).
    calibration_speeds : tuple of float
        Fractions of the planning speed at which the overshoot is calibrated (the largest M
        counts: robots run at every speed up to it).
    reliability_floor : float
        R_floor ∈ (0, 1] of the fixed multiplier cap λ_max (behind the saturation cap).
    restore_after_s : float, s
        A robot's c_i < 0 must persist this long to trigger restoration.
    start_transient_s : float, s
        No restoration before (routes start from λ = 0, so every c_i = −r_i at first).
    check_period_s : float, s
        Shortest time between two reference solves.
    progress : float
        Smallest fall of the total shortfall per check for restoration to go on.
    braking_reserve : bool
        Mechanism 4 (in a world with a braking capability).
    reserve_deceleration : float
        a′ / a ∈ (0, 1] of the braking reserve.
    repair_rounds : int
        Mechanism 5's longest path, in links (0: no route repair); also how many hops down the
        paths mechanism 4's capacity looks (at least 1).
    noise_deadband_sigmas : float
        Mechanism 7: with localisation noise σ, a robot whose coverage step is shorter than
        this many σ stops, and moves again only once its step is twice as long (0: off).
    calibrated_braking : bool
        Mechanism 8 (in a world with a braking capability): the braking margins from the
        measured stops of the scenario's robot model and for the speed a robot can reach by
        the end of the step.
    """

    kappa: float | None = None
    calibration_speeds: tuple[float, ...] = (1.0, 0.7, 0.4)
    reliability_floor: float = 0.05
    restore_after_s: float = 0.5
    start_transient_s: float = 1.0
    check_period_s: float = 0.25
    progress: float = 1e-4
    braking_reserve: bool = True
    reserve_deceleration: float = 0.5
    repair_rounds: int = 5
    noise_deadband_sigmas: float = 6.0
    calibrated_braking: bool = True

    def __post_init__(self) -> None:
        if self.kappa is not None and not (np.isfinite(self.kappa) and self.kappa >= 0):
            raise ValueError(f"kappa={self.kappa} must be finite and >= 0 or None")
        if not self.calibration_speeds or not all(0 < f <= 1 for f in self.calibration_speeds):
            raise ValueError(
                f"calibration_speeds={self.calibration_speeds} must be fractions in (0, 1]"
            )
        if not 0 < self.reliability_floor <= 1:
            raise ValueError(f"reliability_floor={self.reliability_floor} must be in (0, 1]")
        if not 0 < self.reserve_deceleration <= 1:
            raise ValueError(f"reserve_deceleration={self.reserve_deceleration} must be in (0, 1]")
        for name in ("restore_after_s", "start_transient_s", "check_period_s", "progress"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value} must be finite and >= 0")


class SpeedGovernor:
    """Steps scaled to at most α_plan Δt, α_plan = α / (1 + κ) (mechanism 1 of the module).

    Parameters
    ----------
    speed_mps : float
        α > 0, the bound the measured point speed must keep.
    control_period_s : float
        Δt > 0.
    kappa : float
        κ ≥ 0.

    Examples
    --------
    >>> g = SpeedGovernor(speed_mps=0.5, control_period_s=0.01, kappa=0.25)
    >>> g.plan_speed_mps
    0.4
    >>> g.govern(np.array([[0.005, 0.0], [0.001, 0.0]])).tolist()
    [[0.004, 0.0], [0.001, 0.0]]
    """

    def __init__(self, *, speed_mps: float, control_period_s: float, kappa: float) -> None:
        if not (np.isfinite(speed_mps) and speed_mps > 0):
            raise ValueError(f"speed_mps={speed_mps} must be finite and > 0")
        if not (np.isfinite(control_period_s) and control_period_s > 0):
            raise ValueError(f"control_period_s={control_period_s} must be finite and > 0")
        if not (np.isfinite(kappa) and kappa >= 0):
            raise ValueError(f"kappa={kappa} must be finite and >= 0")
        self.speed_mps = float(speed_mps)
        self.control_period_s = float(control_period_s)
        self.kappa = float(kappa)

    @property
    def plan_speed_mps(self) -> float:
        """α_plan = α / (1 + κ), m/s."""
        return self.speed_mps / (1.0 + self.kappa)

    @property
    def step_m(self) -> float:
        """α_plan Δt, the longest step, m."""
        return self.plan_speed_mps * self.control_period_s

    def govern(self, steps: np.ndarray) -> np.ndarray:
        """(N, 2) steps δ_i scaled by min(1, α_plan Δt / ‖δ_i‖) (a new array)."""
        steps = np.asarray(steps, dtype=float)
        norm = np.sqrt(np.einsum("ij,ij->i", steps, steps))
        limit = self.step_m
        scale = np.where(norm > limit, limit / np.where(norm > 0, norm, 1.0), 1.0)
        return steps * scale[:, None]


class BrakingReserve:
    """Steps that lower a linearised constraint scaled to keep a braking reserve (mechanism 4).

    Parameters
    ----------
    deceleration_mps2 : float
        a′ > 0, the deceleration the reserve is computed for.
    latency_s : float, s
        τ ≥ 0, the time before a new command takes effect.
    control_period_s : float, s
        Δt > 0.

    Examples
    --------
    A robot 1 cm of slack from c = 0 (‖g‖ = 1 per metre), stepping 5 mm straight down the
    gradient at 0.5 m/s with a′ = 2 m/s²: stopping from 0.5 m/s takes 62.5 mm, so the step is cut
    to s = 0.362, a speed of 0.18 m/s whose braking distance (8.2 mm) the remaining slack holds:

    >>> r = BrakingReserve(deceleration_mps2=2.0, latency_s=0.0, control_period_s=0.01)
    >>> s = r.fractions(
    ...     steps=np.array([[0.005, 0.0]]),
    ...     value=np.array([0.01]),
    ...     gradient=np.array([[-1.0, 0.0]]),
    ...     robot=np.array([0]),
    ...     constraint=np.array([0]),
    ... )
    >>> round(float(s[0]), 4)
    0.362
    >>> v = s[0] * 0.5
    >>> bool(0.01 - s[0] * 0.005 - v**2 / 4.0 >= -1e-15)
    True
    """

    def __init__(
        self, *, deceleration_mps2: float, latency_s: float, control_period_s: float
    ) -> None:
        if not (np.isfinite(deceleration_mps2) and deceleration_mps2 > 0):
            raise ValueError(f"deceleration_mps2={deceleration_mps2} must be finite and > 0")
        if not (np.isfinite(latency_s) and latency_s >= 0):
            raise ValueError(f"latency_s={latency_s} must be finite and >= 0")
        if not (np.isfinite(control_period_s) and control_period_s > 0):
            raise ValueError(f"control_period_s={control_period_s} must be finite and > 0")
        self.deceleration_mps2 = float(deceleration_mps2)
        self.latency_s = float(latency_s)
        self.control_period_s = float(control_period_s)

    def fractions(
        self,
        *,
        steps: np.ndarray,
        value: np.ndarray,
        gradient: np.ndarray,
        robot: np.ndarray,
        constraint: np.ndarray,
        speed_mps: np.ndarray | None = None,
        velocity_mps: np.ndarray | None = None,
    ) -> np.ndarray:
        """Largest s_i ∈ [0, 1] per robot keeping every row's reserve, (N,).

        Parameters
        ----------
        steps : (N, 2) m, the planned δ_i
        value : (P,) c_j of each row (clipped at 0: a row at c_j < 0 keeps no slack)
        gradient : (P, 2) ∇_{x_i} c_j of each row, per metre
        robot : (P,) i, the robot whose step the row constrains
        constraint : (P,) j, the constraint the row linearises (rows of one j share its slack)
        speed_mps : (N,) m/s, optional
            The speed each robot has reached: it stops from the larger of that and its step's
            speed (a robot slower to brake than its plan keeps the reserve of its real speed;
            one already too fast for its slack gets s = 0, the shortest stop).
        velocity_mps : (N, 2) m/s, optional
            The velocity each robot's point has (over the last interval). A differential
            drive's point keeps going where it goes while it turns to a new command, so it
            stops along the worse of its step's direction and its velocity's: a row its
            velocity lowers counts even when its step does not, and a robot whose stop along
            its velocity uses more than its slack gets s = 0 unless its step raises the row at
            least as fast as the velocity lowers it (the step is then itself the way back).
        """
        d = np.asarray(steps, dtype=float)
        n = d.shape[0]
        robot = np.asarray(robot, dtype=np.int64)
        g = np.asarray(gradient, dtype=float)
        g_norm = np.sqrt(np.einsum("pj,pj->p", g, g))
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        rate = np.einsum("pj,pj->p", g, d[robot])  # gᵀδ, < 0: the step lowers c_j
        # Below rounding a row is not lowered (a recovering robot's own row, kept at gᵀδ ≥ 0).
        lowers = rate < -1e-9 * g_norm * length[robot]
        # Along the velocity: gᵀv̂ per metre, < 0 where the point's motion lowers the row.
        drift = np.zeros(rate.size)
        if velocity_mps is not None:
            v = np.asarray(velocity_mps, dtype=float)[robot]
            v_len = np.sqrt(np.einsum("pj,pj->p", v, v))
            along = np.einsum("pj,pj->p", g, v)
            moving = along < -1e-9 * g_norm * v_len
            drift[moving] = along[moving] / v_len[moving]
        active = lowers | (drift < 0)
        s = np.ones(n)
        if not active.any():
            return s
        p, j = robot[active], np.asarray(constraint, dtype=np.int64)[active]
        share = np.bincount(j, minlength=int(j.max()) + 1)[j]  # steps lowering the same c_j
        c = np.maximum(np.asarray(value, dtype=float)[active], 0.0) / share
        q = np.minimum(rate[active], 0.0)  # gᵀδ per unit s where the step lowers c_j
        step = length[p]
        safe_step = np.where(step > 0, step, 1.0)
        speed = step / self.control_period_s
        # c + s q (1 + τ v/‖δ‖) + s² q v²/(2a′‖δ‖) ≥ 0: the step, then stopping from s v.
        lin = q * (1.0 + self.latency_s * speed / safe_step)
        quad = q * speed**2 / (2.0 * self.deceleration_mps2 * safe_step)
        ok = c + lin + quad >= 0
        root = 2.0 * c / np.where(ok, 1.0, -lin + np.sqrt(lin * lin - 4.0 * quad * c))
        frac = np.where(ok, 1.0, np.clip(root, 0.0, 1.0))
        if speed_mps is not None:
            # Stopping from the speed reached along the worse of the step's direction and the
            # velocity's: c + s q − w b(v_r) ≥ 0, w = max(−gᵀδ̂, −gᵀv̂, 0), linear in s.
            v_r = np.asarray(speed_mps, dtype=float)[p]
            coast = v_r**2 / (2.0 * self.deceleration_mps2) + self.latency_s * v_r
            w = np.maximum(-q / safe_step, -drift[active])
            left = c - w * coast
            cut = np.where(left + q >= 0, 1.0, left / np.where(q < 0, -q, 1.0))
            # A step that raises the row at least as fast as the velocity lowers it is kept.
            back = rate[active] / safe_step >= -drift[active]
            cut = np.where((q < 0) | ~back, cut, 1.0)
            frac = np.minimum(frac, np.clip(cut, 0.0, 1.0))
        np.minimum.at(s, p, frac)
        return s

    def govern(
        self,
        steps: np.ndarray,
        *,
        value: np.ndarray,
        gradient: np.ndarray,
        robot: np.ndarray,
        constraint: np.ndarray,
        speed_mps: np.ndarray | None = None,
        velocity_mps: np.ndarray | None = None,
    ) -> np.ndarray:
        """``steps`` scaled by :meth:`fractions` (a new array)."""
        s = self.fractions(
            steps=steps,
            value=value,
            gradient=gradient,
            robot=robot,
            constraint=constraint,
            speed_mps=speed_mps,
            velocity_mps=velocity_mps,
        )
        return np.asarray(steps, dtype=float) * s[:, None]


def capacity_rows(
    links: Links,
    routes: np.ndarray,
    rates: np.ndarray,
    grad_rates: np.ndarray,
    *,
    margin: float,
    rounds: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each robot's capacity slack κ_i and its linearisation in the robots that move it.

    κ_i = Out_i − Σ_k T_ki R_ki − r_i (:func:`path_capacity`): c_i (eq. 8) when robot i spends
    all its time (Σ_j T_ij ≤ 1) on its most reliable links, each carrying what the nodes beyond
    it can pass on within ``rounds`` hops, the inflows and the rate as they are — the most any
    routing of its own outflow can make of c_i. While κ_i > c_i the routing can answer a fall
    of c_i (it raises T on a link that weakens, or moves time to a link that can carry more);
    once κ_i is spent the paths are saturated and c_i falls with R.

    Returns
    -------
    value : (P,) κ_i of each row
    gradient : (P, 2) ∇_{x_p}κ_i (r_i's dependence on the other robots left out)
    robot : (P,) p, the robot whose step the row constrains: i itself (the first N rows, in
        order), then every robot whose position moves κ_i — the senders into i, the far ends
        of the links robot i's time is on, and, through their caps, the robots on the paths
        beyond
    constraint : (P,) i
    """
    n = links.n_robots
    kappa, jac = path_capacity(links, routes, rates, grad_rates, margin=margin, rounds=rounds)
    i_all = np.arange(n)
    moves = np.any(jac != 0.0, axis=2)
    moves[i_all, i_all] = False
    i, p = np.nonzero(moves)
    return (
        np.concatenate([kappa, kappa[i]]),
        np.concatenate([jac[i_all, i_all], jac[i, p]]),
        np.concatenate([i_all, p]),
        np.concatenate([i_all, i]),
    )


def path_capacity(
    links: Links,
    routes: np.ndarray,
    rates: np.ndarray,
    grad_rates: np.ndarray,
    *,
    margin: float,
    rounds: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's path capacity slack κ_i and its Jacobian in every robot's position.

    κ_i = Out_i − Σ_k T_ki R_ki − r_i, Out_i the most robot i's whole time can send on given
    what the nodes beyond can pass on. A link i → l carries at most cap_il of robot i's flow
    with l staying at c_l ≥ m: into an AP any; into a robot l, κ_l − m + T_il R_il (its
    largest outflow less its rate, the margin and its *other* inflows), never below what the
    link carries now. Out_i spreads robot i's time over its links, most reliable first, each
    up to its cap (a fractional knapsack: capped links carry cap, the one where the time runs
    out carries R_f × what is left). Starting from the outflows as they are (κ_l = c_l, so
    cap = T R + the surplus c_l − m) and repeated ``rounds`` times, each round looks one hop
    further down the paths.

    The Jacobian follows the same recursion: Out_i = Σ_capped cap_e + R_f (1 − Σ_capped
    cap_e / R_e), so ∂Out_i = Σ_capped [(1 − R_f / R_e) ∂cap_e + cap_e R_f / R_e² ∂R_e]
    + t_f ∂R_f, and ∂cap_e = ∂κ_l + T_e ∂R_e (the link's own flow cancels from κ_l) where
    the cap is l's, T_e ∂R_e where it is the floor. r_i's dependence on the other robots is
    left out (as in :func:`capacity_rows`).

    Returns
    -------
    kappa : (N,) κ_i
    jacobian : (N, N, 2) ∂κ_i/∂x_p, per metre
    """
    n, n_aps = links.n_robots, links.n_aps
    src, dst, rel = links.src, links.dst, links.reliability
    T = np.asarray(routes, dtype=float)
    rates = np.asarray(rates, dtype=float)
    n_links = src.size
    flow = T * rel
    inflow = np.bincount(dst, weights=flow, minlength=n + n_aps)[:n]
    to_robot = dst < n
    d_r = np.where(to_robot, dst, 0)
    # ∂R_e: +R′ u at its sender, −R′ u at a robot receiving it (L, N, 2).
    g_link = np.zeros((n_links, n, 2))
    du = links.derivative[:, None] * links.unit
    g_link[np.arange(n_links), src] += du
    g_link[np.flatnonzero(to_robot), dst[to_robot]] -= du[to_robot]
    fixed = np.zeros((n, n, 2))  # −Σ_in T ∂R − ∂r_i: the terms no round changes
    np.add.at(fixed, d_r[to_robot], -T[to_robot, None, None] * g_link[to_robot])
    fixed[np.arange(n), np.arange(n)] -= np.asarray(grad_rates, dtype=float)
    out = np.bincount(src, weights=flow, minlength=n)
    j_out = np.zeros((n, n, 2))
    np.add.at(j_out, src, T[:, None, None] * g_link)
    kappa = out - inflow - rates
    jac = j_out + fixed
    order = np.lexsort((-rel, src))
    starts = np.ones(order.size, dtype=bool)
    starts[1:] = src[order][1:] != src[order][:-1]
    group = np.cumsum(starts) - 1
    positive = rel > 0.0
    safe_rel = np.where(positive, rel, 1.0)
    for _ in range(max(int(rounds), 0)):
        own_cap = kappa[d_r] - margin + flow
        binding = to_robot & (own_cap > flow)
        cap = np.where(to_robot, np.maximum(own_cap, flow), np.inf)
        j_cap = T[:, None, None] * g_link
        j_cap[binding] += jac[d_r[binding]]
        u = np.where(positive, np.minimum(cap / safe_rel, 1.0), 0.0)
        us = u[order]
        total = np.cumsum(us)
        before = total - us - (total - us)[starts][group]
        ts = np.clip(1.0 - before, 0.0, us)
        time = np.empty_like(ts)
        time[order] = ts
        capped = positive & (cap < rel) & (time > 0.0) & (time >= u * (1.0 - 1e-12))
        last = (time > 0.0) & ~capped  # the link where the robot's time runs out
        r_f = np.zeros(n)
        r_f[src[last]] = rel[last]
        coef_cap = np.where(capped, 1.0 - r_f[src] / safe_rel, 0.0)
        coef_rel = np.where(last, time, 0.0)
        coef_rel[capped] = cap[capped] * r_f[src[capped]] / rel[capped] ** 2
        out = np.bincount(src, weights=np.where(capped, cap, time * rel), minlength=n)
        j_out = np.zeros((n, n, 2))
        np.add.at(j_out, src, coef_cap[:, None, None] * j_cap + coef_rel[:, None, None] * g_link)
        kappa = out - inflow - rates
        jac = j_out + fixed
    return kappa, jac


def saturation_bound(links: Links, multipliers: np.ndarray, *, weight: float) -> np.ndarray:
    """λ̄_i: at λ_i ≥ λ̄_i, the others' multipliers fixed, robot i's routes and its neighbours'
    routes into it are those of λ_i → ∞, (N,) (mechanism 2 of the module).

    Robot i's routes (eq. 17) are T_ij = (R_ij(λ_i − λ_j) − ν_i)⁺/2w with the water level
    ν_i. As λ_i grows, its time goes to its most reliable link b alone (the gains differ by
    λ_i(R_ib − R_ij)) and stays there: T_ib = 1 and T_ij = 0 once ν_i = R_ib(λ_i − λ_b) − 2w ≥ 0
    and R_ij(λ_i − λ_j) ≤ ν_i for every other link, i.e.

        λ_i ≥ λ_b + 2w/R_ib   and   λ_i ≥ (2w + R_ib λ_b − R_ij λ_j)/(R_ib − R_ij),

    (λ of an AP 0). A neighbour k routes nothing into i once λ_i ≥ λ_k (its gain
    R_ki(λ_k − λ_i) ≤ 0), a sufficient condition. λ̄_i is the largest of these; ∞ where robot
    i's best R is shared by two links (the split between them never settles), 0 for a robot
    without links.

    Examples
    --------
    One robot with two links to APs: all its time on the more reliable one once
    λ (R_1 − R_2) ≥ 2w (the other condition, λ R_1 ≥ 2w, is weaker here).

    >>> from covcomm.channel import Channel, links as make_links
    >>> lk = make_links(np.array([[0.0, 0.0]]), np.array([[0.4, 0.0], [-0.5, 0.0]]), Channel())
    >>> lk.reliability.round(3).tolist()
    [0.741, 0.259]
    >>> float(saturation_bound(lk, np.zeros(1), weight=1.0)[0].round(3))
    4.154
    """
    n = links.n_robots
    lam = np.asarray(multipliers, dtype=float)
    two_w = 2.0 * float(weight)
    bound = np.zeros(n)
    src, dst, rel = links.src, links.dst, links.reliability
    if src.size == 0:
        return bound
    lam_nodes = np.zeros(n + links.n_aps)
    lam_nodes[:n] = lam
    best = np.full(n, -np.inf)
    np.maximum.at(best, src, rel)
    is_best = rel == best[src]
    ties = np.bincount(src[is_best], minlength=n) > 1
    b = np.full(n, -1)
    b[src[is_best][::-1]] = np.flatnonzero(is_best)[::-1]  # links sorted by src: one each
    has = b >= 0
    lam_b = np.where(has, lam_nodes[dst[np.maximum(b, 0)]], 0.0)
    r_b = np.where(has, rel[np.maximum(b, 0)], 1.0)
    bound[has] = lam_b[has] + two_w / r_b[has]
    other = np.flatnonzero(~is_best)
    i = src[other]
    gap = r_b[i] - rel[other]
    np.maximum.at(bound, i, (two_w + r_b[i] * lam_b[i] - rel[other] * lam_nodes[dst[other]]) / gap)
    into = dst < n
    np.maximum.at(bound, dst[into], lam[src[into]])
    bound[ties] = np.inf
    return bound


def saturation_cap(links: Links, multipliers: np.ndarray, *, weight: float) -> np.ndarray:
    """The multipliers lowered to :func:`saturation_bound` where no route changes, (N,).

    Every robot above its bound is lowered to it at once, and the routes stay those of the
    given multipliers: a link i → j that carries time has λ_j < λ_i ≤ λ̄_j (i routes into j),
    so its far end is not lowered; a lowered robot j keeps λ_j ≥ λ_i for every robot i with a
    link into it, so no link into it gains; and a lowered robot's own routes are saturated
    at the neighbours' multipliers as they are. A route test guards the rounding (large λ̄
    where two links nearly tie): where the lowered multipliers' routes differ from the given
    ones' by more than 1e-12, the robots at both ends of such a link keep their multiplier and
    the test is repeated. So ``primal(links, result)`` equals ``primal(links, multipliers)``
    to 1e-12, and a robot's multiplier only winds up while raising it still changes a route.
    Returns ``multipliers`` itself when nothing is lowered.
    """
    lam = np.asarray(multipliers, dtype=float)
    lowered = np.minimum(lam, saturation_bound(links, lam, weight=weight))
    n = links.n_robots
    routes = None
    for _ in range(n):
        down = lowered < lam
        if not down.any():
            return lam
        routes = primal(links, lam, weight=weight) if routes is None else routes
        moved = np.abs(primal(links, lowered, weight=weight) - routes) > 1e-12
        if not moved.any():
            return lowered
        keep = np.zeros(n, dtype=bool)
        keep[links.src[moved]] = True
        ends = links.dst[moved]
        keep[ends[ends < n]] = True
        keep &= down
        if not keep.any():  # routes moved with no lowered robot at either end: keep all
            return lam
        lowered[keep] = lam[keep]
    return lam


class MultiplierCap:
    """λ_i ∈ [0, λ_max], λ_max = 2wN / R_floor (mechanism 2 of the module: the backstop
    behind :func:`saturation_cap`).

    Examples
    --------
    >>> MultiplierCap(weight=1.0, n_robots=14, reliability_floor=0.05).max_multiplier
    560.0
    """

    def __init__(self, *, weight: float, n_robots: int, reliability_floor: float) -> None:
        if not (weight > 0 and n_robots >= 1 and 0 < reliability_floor <= 1):
            raise ValueError(
                f"weight={weight} > 0, n_robots={n_robots} >= 1 and reliability_floor="
                f"{reliability_floor} in (0, 1] required"
            )
        self.max_multiplier = 2.0 * float(weight) * int(n_robots) / float(reliability_floor)

    def clip(self, multipliers: np.ndarray) -> tuple[np.ndarray, int]:
        """The multipliers clipped, and how many were above the cap."""
        lam = np.asarray(multipliers, dtype=float)
        above = int(np.count_nonzero(lam > self.max_multiplier))
        return (np.minimum(lam, self.max_multiplier) if above else lam), above


def first_hops(links: Links) -> np.ndarray:
    """Each robot's first hop on its most reliable path to any AP, (N,) node index or −1.

    The path maximises Π R over its links (shortest path in −log R); −1 for a robot with no
    path to an AP.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    n, k = links.n_robots, links.n_aps
    nodes = n + k
    cost = -np.log(np.clip(links.reliability, 1e-300, 1.0)) + 1e-12  # > 0: csgraph drops zeros
    # Reversed graph: distances from the APs (through a virtual sink) back to every robot.
    sink = nodes
    rows = np.concatenate([links.dst, np.full(k, sink)])
    cols = np.concatenate([links.src, np.arange(n, nodes)])
    data = np.concatenate([cost, np.full(k, 1e-12)])
    graph = csr_matrix((data, (rows, cols)), shape=(nodes + 1, nodes + 1))
    dist, pred = dijkstra(graph, indices=sink, return_predecessors=True)
    # pred[i] in the reversed graph is the node after i on its path to the sink.
    hop = pred[:n].astype(np.int64)
    hop[~np.isfinite(dist[:n])] = -1
    hop[hop == sink] = -1
    return hop


def repair_routes(
    links: Links,
    routes: np.ndarray,
    rates: np.ndarray,
    *,
    margin: float | np.ndarray,
    rounds: int,
) -> tuple[np.ndarray, int]:
    """Routes with each short robot's deficit carried to an AP or a robot with surplus
    (mechanism 5).

    A robot k can pass on extra inflow while it has unused time, 1 − Σ_j T_kj: sending a more
    on its link to l costs it a / R_kl of that time and leaves its c_k as it was; a robot with
    surplus s_k = c_k − m > 0 can take up to s_k more inflow and stay at m; an AP takes any.
    A short robot i (c_i < m) sends its deficit along the most reliable path (shortest in
    −log R) over links whose sender has time left, to the nearest AP or robot with surplus,
    as much as the path carries: min(m − c_i, each sender's time × its link's R, the end's
    surplus), each sender raising its T by its share / R. Repeated while the robot is short
    and a path is left, the least short robots first (each path spends the robot's need or its
    time, or a later sender's time, or the end's surplus, so at most N + 1 paths a robot). So no
    robot on the way ends below m or above all its time, T only grows, and what no path can
    carry stays where it is. A path is at most ``rounds`` links (one message each way per
    link).

    Returns
    -------
    T : (L,) the repaired routes (a new array)
    moved : how many paths carried a deficit
    """

    n = links.n_robots
    T = np.array(routes, dtype=float, copy=True)
    if links.n_links == 0 or rounds < 1:
        return T, 0
    short = margin - constraint(links, T, rates)
    if not (short > 0).any():
        return T, 0
    src, rel = links.src, links.reliability
    spare = np.maximum(1.0 - np.bincount(src, weights=T, minlength=n), 0.0)
    surplus = np.maximum(-short, 0.0)
    cost = -np.log(np.clip(rel, 1e-300, 1.0)) + 1e-12  # > 0: csgraph drops zeros
    usable = rel > 0.0
    moved = 0
    for i in np.flatnonzero(short > 0)[np.argsort(short[short > 0], kind="stable")]:
        for _ in range(n + 1):
            need = short[i]
            if need <= 1e-15 or spare[i] <= 1e-15:
                break
            found = _carrying_path(
                links, int(i), usable & (spare[src] > 1e-15), spare, surplus, cost, rounds
            )
            if found is None:
                break
            path, edge, goal, carry = found
            first = edge[0]
            amount = min(need, spare[i] * rel[first], carry)
            if amount <= 1e-15:
                break
            T[edge] += amount / rel[edge]
            spare[path[:-1]] -= amount / rel[edge]
            if goal < n:
                surplus[goal] -= amount
            short[i] -= amount
            moved += 1
        if short[i] > 1e-15 and spare[i] <= 1e-15:
            moved += _reclaim(links, T, int(i), short, spare, surplus, cost, rounds)
    return T, moved


def admit_inflow(
    links: Links,
    routes: np.ndarray,
    rates: np.ndarray,
    *,
    margin: float,
) -> tuple[np.ndarray, int]:
    """Routes with the inflow of each short relay out of time cut back to what it can pass on,
    as far as its senders stay better off than it (mechanism 5, admission).

    A relay j with c_j < m and all its time spent cannot raise c_j itself, and the repair
    cannot carry its deficit on (no path through it has time). Its deficit is inflow it
    cannot pass on: the routing moved a sender onto a link into it, strengthening as the two
    close in, faster than the dual iteration raises λ_j. Each sender k (most slack first)
    takes back a of its flow on k → j: its time a / R_kj goes to its other used links in
    equal shares (the water level of eq. 17 falling, exact while no link joins them), or
    stays unused when it has none (the repair then carries k's deficit on). Every c moves
    linearly in a: c_j by +a, c_k by −a + Σ_l (a / R_kj / n_k) R_kl, each robot l gaining
    inflow by −(a / R_kj / n_k) R_kl. a is the largest with c_j ≤ m, a ≤ the link's flow,
    and c_j ≤ c_p for every robot p that loses by it (the robots equalised where they meet),
    so no robot ends below the lowest c among those the cut touched: the worst violation
    never grows.

    Returns
    -------
    T : (L,) the routes (a new array)
    cuts : how many links' flows were cut
    """
    n = links.n_robots
    T = np.array(routes, dtype=float, copy=True)
    if links.n_links == 0:
        return T, 0
    src, dst, rel = links.src, links.dst, links.reliability
    c = constraint(links, T, rates)
    into = dst < n
    inflow = np.bincount(dst[into], weights=T[into] * rel[into], minlength=n)
    used = np.bincount(src, weights=T, minlength=n)
    relays = np.flatnonzero((c < margin - 1e-15) & (used >= 1.0 - 1e-9) & (inflow > 1e-15))
    cuts = 0
    for j in relays[np.argsort(c[relays], kind="stable")]:
        feeding = np.flatnonzero(into & (dst == j) & (T > 0.0) & (rel > 0.0))
        for e in feeding[np.argsort(-c[src[feeding]], kind="stable")]:
            if c[j] >= margin - 1e-15:
                break
            k = src[e]
            others = np.flatnonzero((src == k) & (T > 0.0))
            others = others[others != e]
            share = 1.0 / (rel[e] * others.size) if others.size else 0.0
            slope = np.zeros(n)  # ∂c_p/∂a
            slope[k] = -1.0 + share * float(np.sum(rel[others]))
            onward = others[dst[others] < n]
            np.add.at(slope, dst[onward], -share * rel[onward])
            a = min(T[e] * rel[e], margin - c[j])
            losing = np.flatnonzero(slope < 0.0)
            if losing.size:
                a = min(a, float(np.min((c[losing] - c[j]) / (1.0 - slope[losing]))))
            if a <= 1e-15:
                continue
            T[e] -= a / rel[e]
            if others.size:
                T[others] += share * a
            c = constraint(links, T, rates)
            cuts += 1
    np.maximum(T, 0.0, out=T)
    return T, cuts


def _carrying_path(
    links: Links,
    i: int,
    ok: np.ndarray,
    spare: np.ndarray,
    surplus: np.ndarray,
    cost: np.ndarray,
    rounds: int,
) -> tuple[list[int], np.ndarray, int, float] | None:
    """Robot i's most reliable path (cost −log R over the links ``ok``) to the nearest AP or
    robot with surplus: its nodes, its links, its end, and what it carries beyond robot i
    (each later sender's time × R, the end's surplus); None without one within ``rounds``."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    n, n_nodes = links.n_robots, links.n_robots + links.n_aps
    src, dst, rel = links.src, links.dst, links.reliability
    graph = csr_matrix((cost[ok], (src[ok], dst[ok])), shape=(n_nodes, n_nodes))
    dist, pred = dijkstra(graph, indices=i, return_predecessors=True)
    end = np.concatenate([surplus > 1e-15, np.ones(links.n_aps, dtype=bool)])
    end[i] = False
    dist = np.where(end & np.isfinite(dist), dist, np.inf)
    goal = int(np.argmin(dist))
    if not np.isfinite(dist[goal]):
        return None
    path = [goal]
    while path[-1] != i:
        path.append(int(pred[path[-1]]))
    path.reverse()
    if len(path) - 1 > rounds:
        return None
    edge = np.searchsorted(src * n_nodes + dst, np.array(path[:-1]) * n_nodes + np.array(path[1:]))
    carry = float(np.min(spare[path[1:-1]] * rel[edge[1:]])) if len(path) > 2 else np.inf
    if goal < n:
        carry = min(carry, surplus[goal])
    return path, edge, goal, carry


def _reclaim(
    links: Links,
    T: np.ndarray,
    i: int,
    short: np.ndarray,
    spare: np.ndarray,
    surplus: np.ndarray,
    cost: np.ndarray,
    rounds: int,
) -> int:
    """Robot i, short and out of time: time moved from its least reliable outgoing links to
    the first link of its most reliable path that can carry more (in place; 1 or 0).

    Moving τ of its time from a link of reliability R_ij to the path's first link R_1 > R_ij
    raises c_i by τ (R_1 − R_ij), lowers j's inflow (c_j only rises) and sends τ R_1 more down
    the path, which carries it as in :func:`repair_routes`.
    """
    n = links.n_robots
    src, rel = links.src, links.reliability
    ok = (rel > 0.0) & ((spare[src] > 1e-15) | (src == i))
    found = _carrying_path(links, i, ok, spare, surplus, cost, rounds)
    if found is None:
        return 0
    path, edge, goal, carry = found
    r1 = rel[edge[0]]
    mine = np.flatnonzero((src == i) & (rel < r1) & (T > 0.0))
    moved_flow = 0.0
    for e in mine[np.argsort(rel[mine], kind="stable")]:
        if short[i] <= 1e-15 or moved_flow >= carry - 1e-15:
            break
        tau = min(T[e], short[i] / (r1 - rel[e]), (carry - moved_flow) / r1)
        T[e] -= tau
        T[edge[0]] += tau
        short[i] -= tau * (r1 - rel[e])
        moved_flow += tau * r1
    if moved_flow <= 1e-15:
        return 0
    T[edge[1:]] += moved_flow / rel[edge[1:]]
    spare[path[1:-1]] -= moved_flow / rel[edge[1:]]
    if goal < n:
        surplus[goal] -= moved_flow
    return 1


@dataclass(frozen=True, eq=False)
class RepairRouter(DualRouter):
    """The dual router (eq. 17–18) whose returned routes are :func:`admit_inflow`'s (with
    ``admit``), then :func:`repair_routes`'s.

    The multipliers are the dual iteration's, untouched: admission and repair fill the gap
    while the dual iteration catches up with the motion, and they vanish once every c_i ≥ m
    on its own.
    """

    rounds: int = 5
    admit: bool = True

    def _iterate(self, links: Links, rates: np.ndarray, lam: np.ndarray) -> RoutingResult:
        res = super()._iterate(links, rates, lam)
        T = res.T
        if self.admit:
            T, _ = admit_inflow(links, T, rates, margin=self.margin)
        T, _ = repair_routes(links, T, rates, margin=self.margin, rounds=self.rounds)
        c = constraint(links, T, rates)
        status = RoutingStatus.FEASIBLE if (c >= 0.0).all() else RoutingStatus.VIOLATED
        return RoutingResult(T=T, lam=res.lam, c=c, status=status, iterations=res.iterations)


def routes_at(
    planned: Links, T: np.ndarray, seen: np.ndarray, access_points: np.ndarray, channel: Channel
) -> tuple[Links, np.ndarray]:
    """The links at the ``seen`` positions and the routes ``T`` of the ``planned`` links
    carried over to them (a link only one of the two has: T = 0 there), ((L′,) Links, (L′,)).

    A controller that plans from positions predicted over the latency computes its routes
    there too, but they carry the data from t_k on, while the team is still where it was
    seen: a route on a link that the prediction strengthens (two robots closing in) counts
    on capacity the link has only once they arrive, and an inflow link that the prediction
    weakens hides data already arriving. Recorded, paper-fast with 30 ms latency and 1 mm
    noise, seed 7, robot 12 at 2.0–2.05 s: 82 % of its time on a link to robot 11 whose R the
    prediction put at 0.031–0.037 while it was 0.017–0.019 at the true positions; its c_i at
    the truth fell to −0.0176 (3.8 × the violation bound) with c_i = m in the controller's
    view.

    Examples
    --------
    Robot 1 predicted 0.45 m from robot 0, seen 0.5 m from it: the same link, weaker now.

    >>> from covcomm.channel import Channel, links
    >>> ch = Channel(0.3, 0.6)
    >>> ahead = links(np.array([[0.0, 0.0], [0.45, 0.0]]), np.zeros((0, 2)), ch)
    >>> now, T = routes_at(ahead, np.array([0.7, 0.0]), np.array([[0.0, 0.0], [0.5, 0.0]]),
    ...                    np.zeros((0, 2)), ch)
    >>> ahead.reliability.round(4).tolist(), now.reliability.round(4).tolist(), T.tolist()
    ([0.5, 0.5], [0.2593, 0.2593], [0.7, 0.0])
    """
    now = channel_links(seen, access_points, channel)
    width = planned.n_robots + planned.n_aps
    key_planned = planned.src.astype(np.int64) * width + planned.dst
    key_now = now.src.astype(np.int64) * width + now.dst
    at = np.searchsorted(key_planned, key_now)  # links are sorted by (src, dst)
    same = at < key_planned.size
    same[same] = key_planned[at[same]] == key_now[same]
    moved = np.zeros(key_now.size)
    moved[same] = np.asarray(T, dtype=float)[at[same]]
    return now, moved


def newton_lengths(gradient: np.ndarray, curvature: np.ndarray) -> np.ndarray:
    """‖M_i⁻¹∇H_i‖ per robot, (N,) m: the step to the maximiser of eq. 24's objective
    without its constraints."""
    m = np.asarray(curvature, dtype=float)
    g = np.asarray(gradient, dtype=float)
    newton = np.linalg.solve(m, g[..., None])[..., 0]
    return np.sqrt(np.einsum("ij,ij->i", newton, newton))


def delay_gain(
    steps: np.ndarray,
    status: np.ndarray,
    gradient: np.ndarray,
    curvature: np.ndarray,
    *,
    gain: float,
) -> np.ndarray:
    """Coverage steps no longer than ``gain`` × their Newton step ‖M_i⁻¹∇H_i‖ (mechanism 6).

    Near its optimum a robot's QP step (eq. 24) is its Newton step: a loop gain of one per
    control period, which a delay of d periods makes oscillate (the audited runs at 30 ms kept
    chattering at up to α). The loop x ← x + g (x* − x(t − dΔt)) is stable for
    g < 2 sin(π / (2(2d + 1))), which g = 1/(1 + 2d) meets for every d with a margin ≥ 2
    (sin y ≥ 2y/π on [0, π/2]), without relying on the prediction over the latency. Far from
    the optimum the Newton step is longer than the governed step and nothing changes. Only
    robots moving for coverage (status MOVED) are scaled; scaling keeps every constraint.
    """
    d = np.asarray(steps, dtype=float)
    limit = gain * newton_lengths(gradient, curvature)
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    moving = np.asarray(status) == int(MotionStatus.MOVED)
    scale = np.where(moving & (length > limit), limit / np.where(length > 0, length, 1.0), 1.0)
    return d * scale[:, None]


def with_repair(inner: Any, rounds: int) -> Any:
    """``inner`` (a controller with a ``network``) routing with :class:`RepairRouter`
    (mechanism 5), in place; a message-passing controller also repairs its own views
    (``repair``). ``rounds`` ≤ 0: unchanged."""
    if rounds <= 0:
        return inner
    r = inner.network.router
    router = RepairRouter(
        **{
            f.name: getattr(r, f.name)
            for f in dataclasses.fields(r)
            if f.init and f.name != "rounds"
        },
        rounds=int(rounds),
    )
    inner.network = dataclasses.replace(inner.network, router=router)
    if hasattr(inner, "repair"):
        inner.repair = True
    return inner


def safe_fraction(
    positions: np.ndarray,
    steps: np.ndarray,
    safe: SafeCells,
    margin_m: np.ndarray,
    access_points: np.ndarray,
    keepout_m: np.ndarray,
) -> np.ndarray:
    """Largest s ∈ [0, 1] per robot with x_i + s δ_i inside F_i shrunk by margin_i and outside
    every AP disc of radius keepout_i, (N,); 0 for a robot already outside them.
    """
    x = np.asarray(positions, dtype=float)
    d = np.asarray(steps, dtype=float)
    n = x.shape[0]
    cell = safe.cell
    slack = safe.offset - np.einsum("ej,ej->e", safe.normal, x[cell]) - margin_m[cell]
    rate = np.einsum("ej,ej->e", safe.normal, d[cell])
    bound = np.where(rate > 0, slack / np.where(rate > 0, rate, 1.0), np.inf)
    bound = np.where(slack < 0, 0.0, bound)
    s = np.minimum(np.minimum.reduceat(bound, safe.cell_start[:-1]), 1.0)
    s = np.maximum(s, 0.0)
    for a in np.asarray(access_points, dtype=float).reshape(-1, 2):
        # ‖x + s d − a‖² ≥ k²: the step is cut at the first root of the quadratic in s.
        rel = x - a
        qa = np.einsum("ij,ij->i", d, d)
        qb = 2.0 * np.einsum("ij,ij->i", rel, d)
        qc = np.einsum("ij,ij->i", rel, rel) - keepout_m**2
        disc = qb * qb - 4.0 * qa * qc
        hits = (qa > 0) & (disc > 0)
        root = np.where(
            hits, (-qb - np.sqrt(np.where(hits, disc, 0.0))) / (2 * qa + 1e-300), np.inf
        )
        s = np.where(qc < 0, 0.0, np.where((root >= 0) & (root < s), root, s))
    return s.reshape(n)


class FeasibilityRestoration:
    """Mechanism 3 of the module: persistent c_i < 0 → reference check → λ* or relay steps.

    Parameters
    ----------
    options : RobustOptions
    control_period_s : float
    weight, margin : float
        w and the routing margin m of the router.
    """

    def __init__(
        self, options: RobustOptions, *, control_period_s: float, weight: float, margin: float
    ) -> None:
        self.options = options
        self.dt = float(control_period_s)
        self.weight = float(weight)
        self.margin = float(margin)
        self.reset(0)

    def reset(self, n_robots: int) -> None:
        self.bad_s = np.zeros(n_robots)
        self.restoring = np.zeros(n_robots, dtype=bool)
        #: Robots a relay episode brought to c_i ≥ m: they hold their first hop (see `hold`)
        #: for the rest of the run.
        self.holding = np.zeros(n_robots, dtype=bool)
        self._last_check_s = -np.inf
        self._last_shortfall = np.inf
        #: Counters: reference solves, λ* warm starts, relay steps taken, restorations given up.
        self.counts = {"checks": 0, "warm_starts": 0, "relay_steps": 0, "stopped": 0}
        self.events: list[dict[str, Any]] = []

    def observe(self, t_s: float, constraint: np.ndarray) -> bool:
        """Note c_i at t_k; True when a reference check is due."""
        o = self.options
        after = t_s >= o.start_transient_s
        bad = (constraint < 0) & after
        if after and not bad.any():
            # A feasible network ends the episode: the next one is measured from its own
            # start. (The level was reset only by a reference check finding a routing, which
            # a network made feasible by relaying never asks for: recorded, `teams` seed 4,
            # robot 7 relayed to c ≥ m by 6.5 s, short again at 7.5 s when its hop moved,
            # and every check from then to the end said "stopped" against the old episode's
            # level, c_7 = −0.0077 for 12 s.)
            self._last_shortfall = np.inf
        self.bad_s = np.where(bad, self.bad_s + self.dt, 0.0)
        persistent = self.bad_s >= o.restore_after_s - 1e-12
        done = self.restoring & (constraint >= self.margin)  # relaying until c_i ≥ m
        self.restoring &= ~done
        self.holding |= done
        due = t_s - self._last_check_s >= o.check_period_s - 1e-12
        return bool(persistent.any() and due)

    def check(self, t_s: float, links: Links, rates: np.ndarray) -> np.ndarray | None:
        """Solve the reference; λ* to warm-start the multipliers with, or None."""
        self._last_check_s = t_s
        self.counts["checks"] += 1
        ref = solve_reference(links, rates, weight=self.weight, margin=self.margin)
        if ref.status is ReferenceStatus.OPTIMAL:
            self.counts["warm_starts"] += 1
            self.restoring[:] = False
            self._last_shortfall = np.inf
            self.events.append({"t_s": t_s, "action": "warm_start", "robots": []})
            return ref.lam
        if ref.status is ReferenceStatus.INFEASIBLE:
            total = float(ref.shortfall.sum())
            # Once an episode: the multipliers are set at the served routing when the
            # network is first found infeasible — the check whose level is still unset
            # (the first always relays, setting it) — and the dual iteration goes on from
            # there.
            # (Set again at every check, each 0.25 s, the multipliers never left the routing
            # of the positions of that check: recorded, `teams` seed 19, 19 warm starts in
            # 11 s while the least shortfall rose 0.0096 → 0.05 and the worst c_i fell to
            # −0.116 — 0.215 after the transient, 0.016 with one warm start an episode.)
            first = not np.isfinite(self._last_shortfall)
            served = self._served(links, rates, ref.shortfall) if first else None
            if total > self._last_shortfall - self.options.progress:
                # No progress since the last relay began or went on: stop. The level is kept,
                # so relaying starts again only below it by `progress` (the termination rule).
                self.counts["stopped"] += 1
                who = np.flatnonzero(self.restoring).tolist()
                self.events.append({"t_s": t_s, "action": "stopped", "robots": who})
                self.restoring[:] = False
                return served
            self._last_shortfall = total
            chosen = np.zeros_like(self.restoring)
            chosen[list(ref.unroutable)] = True
            self.restoring = chosen
            self.events.append(
                {"t_s": t_s, "action": "relay", "robots": list(ref.unroutable), "shortfall": total}
            )
            return served
        return None

    def _served(self, links: Links, rates: np.ndarray, shortfall: np.ndarray) -> np.ndarray | None:
        """λ* of the reference with each robot's need lowered by its least shortfall, or None.

        Where no routing meets every c_i ≥ m, the dual iteration is left with multipliers
        for a problem without a solution, and robots a routing *could* serve can stay short:
        recorded, `teams` seed 3 (29 robots), robots 15 and 20 unroutable from 6.7 s, robot
        22 routable but at c_22 = −0.003 for 8 s and −0.018 at the end, every check
        returning nothing. Lowering each need by the least-shortfall solution's s_i makes
        the problem feasible (that solution meets it), so its λ* warm-starts the
        multipliers at routes that serve every routable robot to m and the others as far as
        any routing can."""
        ref = solve_reference(links, rates - shortfall, weight=self.weight, margin=self.margin)
        if ref.status is not ReferenceStatus.OPTIMAL:
            return None
        self.counts["warm_starts"] += 1
        return ref.lam

    def steps(
        self,
        positions: np.ndarray,
        links: Links,
        access_points: np.ndarray,
        step_m: float,
    ) -> np.ndarray:
        """Steps of length step_m toward each restoring robot's first hop, (N, 2) m."""
        x = np.asarray(positions, dtype=float)
        out = np.zeros_like(x)
        idx = np.flatnonzero(self.restoring)
        if idx.size == 0:
            return out
        hop = first_hops(links)
        nodes = np.concatenate([x, access_points])
        nearest = (
            np.argmin(np.linalg.norm(x[idx, None, :] - access_points[None], axis=2), axis=1)
            + x.shape[0]
        )
        target = np.where(hop[idx] >= 0, hop[idx], nearest)
        d = nodes[target] - x[idx]
        norm = np.linalg.norm(d, axis=1)
        out[idx] = np.where(norm[:, None] > 0, d / np.where(norm > 0, norm, 1.0)[:, None], 0.0)
        return out * step_m


def hold(
    steps: np.ndarray,
    positions: np.ndarray,
    access_points: np.ndarray,
    links: Links,
    holding: np.ndarray,
) -> np.ndarray:
    """Steps of the holding robots without their component away from their first hop, (N, 2) m.

    A step δ that lengthens the distance d to the hop, δ·u + ‖δ_t‖²/2d > 0 (u the unit vector
    from the first hop to the robot), becomes its tangential part δ_t = δ − (δ·u)u, bent
    inward by ‖δ_t‖²/2d so that the distance to the hop is kept to second order: the robot may
    still slide around its hop
    toward better coverage, never away from it. The caller cuts the result to the safe cell
    and AP keep-outs (it is not a scaling of δ). A zeroed step (an earlier form of the hold)
    left the robot still for the rest of the run, which the strict convergence test counts as
    not free to move: the run never converged.

    Why hold at all: a robot that relaying brought to c_i ≥ m would otherwise let the coverage
    gradient pull it back over the flat edge of R (R′ → 0 near the outer radius), and freeze
    there again: measured on a 28-robot run, a relayed robot released at c_i = 2m was back at
    c_i = −0.0013 seven steps later and frozen for good. The hold is kept for the rest of the
    run (a released hold was undone at once), at the price of the coverage the robot would
    gain by moving away.

    Examples
    --------
    A robot 0.5 m east of its only link's far end, stepping north-east:

    >>> from covcomm.channel import Channel, links as make_links
    >>> x = np.array([[0.0, 0.0], [0.5, 0.0]])
    >>> lk = make_links(x, np.array([[-0.3, 0.0]]), Channel())
    >>> out = hold(np.array([[0.0, 0.0], [0.003, 0.004]]), x, np.array([[-0.3, 0.0]]), lk,
    ...            np.array([False, True]))
    >>> np.round(out[1] * 1e3, 4).tolist()
    [-0.016, 4.0]
    """
    idx = np.flatnonzero(holding)
    if idx.size == 0:
        return steps
    x = np.asarray(positions, dtype=float)
    nodes = np.concatenate([x, np.asarray(access_points, dtype=float).reshape(-1, 2)])
    hop = first_hops(links)[idx]
    idx, hop = idx[hop >= 0], hop[hop >= 0]
    rel = x[idx] - nodes[hop]
    dist = np.sqrt(np.einsum("ij,ij->i", rel, rel))
    u = rel / np.where(dist > 0, dist, 1.0)[:, None]
    along = np.einsum("ij,ij->i", steps[idx], u)
    tangent = steps[idx] - along[:, None] * u
    bend = np.einsum("ij,ij->i", tangent, tangent) / (2.0 * np.where(dist > 0, dist, 1.0))
    # Away: the step lengthens the distance to second order (δ·u + ‖δ_t‖²/2d > 0), which a
    # nearly tangential step with a slight inward component does too.
    away = along + bend > 0
    idx, u, tangent, bend = idx[away], u[away], tangent[away], bend[away]
    held = tangent - bend[:, None] * u
    # Never longer than the plan (a purely tangential δ would gain the bend's square).
    norm = np.sqrt(np.einsum("ij,ij->i", held, held))
    limit = np.sqrt(np.einsum("ij,ij->i", steps[idx], steps[idx]))
    held *= np.where(norm > limit, limit / np.where(norm > 0, norm, 1.0), 1.0)[:, None]
    out = steps.copy()
    out[idx] = held
    return out


#: Algorithm 1's move test c_i ≥ −this in the inner controller: far below any violation bound
#: (∫φ/N · 0.1 ≈ 2e-3–5e-3 here), above the residual a saturated link's dual iteration leaves.
MOVE_TOLERANCE = 1e-6


def robust_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` with the guarded remedies and a move test of c_i ≥ −:data:`MOVE_TOLERANCE`
    (the inner controller's settings). Measured (28 robots, seed 0): robot 22, held at its only
    link's far end with that link saturated and its capacity spent, sat at c_22 = −1e-7 from
    4.75 s on, which the paper's test c_i ≥ 0 froze for the rest of the run; with the tolerance
    it moves along and up its constraint and the run converges (4.75 s)."""
    from covcomm.scenario.builtin import GUARDED_REMEDIES, with_overrides

    return with_overrides(scenario, {**GUARDED_REMEDIES, "motion.move_tolerance": MOVE_TOLERANCE})


@register("robust")
class RobustController:
    """The guarded controller with the speed governor, the multiplier caps and feasibility
    restoration (see the module).

    Parameters
    ----------
    inner : Controller
        A :class:`~covcomm.loop.PaperController` or :class:`~covcomm.comms.MessageController`
        (anything with ``network``, ``state`` and ``margins``).
    governor : SpeedGovernor
    options : RobustOptions
    reserve : BrakingReserve or None
        Mechanism 4; None: off (a world that stops robots at once).
    """

    def __init__(
        self,
        inner: Any,
        *,
        governor: SpeedGovernor,
        options: RobustOptions,
        reserve: BrakingReserve | None = None,
        deadband_m: float = 0.0,
        lead_mps2: float = 0.0,
    ) -> None:
        self.inner = inner
        self.governor = governor
        self.options = options
        self.reserve = reserve
        if not (np.isfinite(deadband_m) and deadband_m >= 0):
            raise ValueError(f"deadband_m={deadband_m} must be finite and >= 0")
        self.deadband_m = float(deadband_m)
        if not (np.isfinite(lead_mps2) and lead_mps2 >= 0):
            raise ValueError(f"lead_mps2={lead_mps2} must be finite and >= 0")
        #: Mechanism 8: the braking margins are for v + lead Δt (capped at α), the speed a
        #: robot can reach by the end of the step it is sent (0: the measured v).
        self.lead_mps2 = float(lead_mps2)
        self._settled: np.ndarray | None = None
        self._sent_speed: np.ndarray | None = None
        net = inner.network
        self.restoration = FeasibilityRestoration(
            options,
            control_period_s=governor.control_period_s,
            weight=net.router.weight,
            margin=net.router.margin,
        )
        self.cap: MultiplierCap | None = None
        self._k = 0
        self._last_points: np.ndarray | None = None

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, world: World, *, options: RobustOptions | None = None
    ) -> RobustController:
        """The inner controller of :func:`robust_scenario`, and κ from the world: 0 where
        robots stop at once (no braking capability: the kinematic world), else calibrated on
        the scenario's robot model at the planning speed (two rounds, the planning speed of
        the first for the second)."""
        options = options or RobustOptions()
        s = robust_scenario(scenario)
        inner: Controller = PaperController.from_scenario(s, world)
        with_repair(inner, options.repair_rounds)
        alpha, dt = s.motion.speed_mps, s.motion.control_period_s
        kappa = options.kappa
        if kappa is None:
            kappa = 0.0
            if world.braking_deceleration_mps2 is not None:
                kappa = calibrated_kappa(s, alpha, options.calibration_speeds)
        governor = SpeedGovernor(speed_mps=alpha, control_period_s=dt, kappa=kappa)
        deadband = options.noise_deadband_sigmas * s.localization.noise_std_m
        reserve = None
        margins = inner.margins  # type: ignore[attr-defined]
        decel = margins.braking_deceleration_mps2 or world.braking_deceleration_mps2
        lead = 0.0
        if options.calibrated_braking and margins.braking_deceleration_mps2 is not None:
            # The robot's own stop, without the actuation latency: the margins hold the
            # latency's motion (τ v, the commands in flight) already, and a trial stopped
            # before its delayed commands arrive would read as a stop from v = 0.
            from covcomm.scenario.builtin import with_overrides

            lag, lead = calibrated_stopping(
                with_overrides(s, {"actuation.latency_s": 0.0}) if s.actuation.latency_s else s,
                governor.plan_speed_mps,
                margins.braking_deceleration_mps2,
                options.calibration_speeds,
            )
            margins.braking_lag_s = lag
        if options.braking_reserve and decel is not None:
            reserve = BrakingReserve(
                deceleration_mps2=options.reserve_deceleration * decel,
                latency_s=margins.latency_s + margins.braking_lag_s,
                control_period_s=dt,
            )
        return cls(
            inner,
            governor=governor,
            options=options,
            reserve=reserve,
            deadband_m=deadband,
            lead_mps2=lead,
        )

    def reset(self, n_robots: int) -> None:
        self.inner.reset(n_robots)
        net = self.inner.network
        self.cap = MultiplierCap(
            weight=net.router.weight,
            n_robots=n_robots,
            reliability_floor=self.options.reliability_floor,
        )
        self.restoration.reset(n_robots)
        #: Multipliers clipped by λ_max, lowered to their saturation bound: counts over the run.
        self.capped = 0
        self.saturated = 0
        self._k = 0
        self._last_points = None
        self._settled = np.zeros(n_robots, dtype=bool)
        self._sent_speed = np.zeros(n_robots)

    def plan(
        self,
        positions: np.ndarray,
        *,
        previous: WorldStepReport | None,
        timings: dict[str, float] | None = None,
    ) -> ControlStep:
        inner = self.inner
        if inner.state is None or self.cap is None:
            raise RuntimeError("reset() the controller before plan()")
        n = inner.state.multipliers.shape[0]
        t_s = self._k * self.governor.control_period_s
        velocity = None
        if previous is not None:  # braking margin for the fastest speed of the interval
            if self._last_points is not None and previous.duration_s > 0:
                velocity = (previous.positions - self._last_points) / previous.duration_s
            self._last_points = np.array(previous.positions, dtype=float, copy=True)
            reached = np.maximum(previous.point_speed, previous.max_point_speed)
            measured = reached
            if self.lead_mps2 > 0 and self._sent_speed is not None:
                # Mechanism 8: the speed at the end of the coming step — a_lead Δt above the
                # speed reached, if the robot was last sent faster than that (it accelerates
                # towards its command; a robot sent to stand keeps the speed it has).
                dv = self.lead_mps2 * self.governor.control_period_s
                cap = np.minimum(self._sent_speed, self.governor.speed_mps)
                reached = np.maximum(reached, np.minimum(reached + dv, cap))
            previous = dataclasses.replace(previous, point_speed=reached)
        x_plan = inner.margins.predict(np.asarray(positions, dtype=float))
        extra = inner.margins.extra(previous, n)
        out = inner.plan(positions, previous=previous, timings=timings)
        if (
            isinstance(inner, PaperController)  # its step's links are its own (a message
            and isinstance(inner.network.router, RepairRouter)  # controller's: the truth)
            and previous is not None
        ):
            out = self._uncertain_routes(out, previous.point_speed, positions)
        state = out.state
        weight = inner.network.router.weight
        lam = saturation_cap(out.links, state.multipliers, weight=weight)
        self.saturated += int(np.count_nonzero(lam < state.multipliers))
        lam, above = self.cap.clip(lam)
        self.capped += above
        steps = self.governor.govern(out.plan.steps)
        status = out.plan.status
        tau = float(inner.margins.latency_s)
        if tau > 0.0:
            steps = delay_gain(
                steps,
                status,
                out.coverage.grad_coverage,
                out.state.curvature,
                gain=self.governor.control_period_s / (self.governor.control_period_s + 2 * tau),
            )
        rest = self.restoration
        if rest.observe(t_s, out.routing.c):
            lam_star = rest.check(t_s, out.links, out.coverage.rates)
            if lam_star is not None:
                lam_star = saturation_cap(out.links, lam_star, weight=weight)
                lam = np.minimum(lam_star, self.cap.max_multiplier)
        if rest.restoring.any():
            steps, status = self._relay(x_plan, out, steps, status, extra)
        if rest.holding.any():
            held = rest.holding & ~rest.restoring
            steps = self._hold(x_plan, out, steps, held, extra)
        if self.reserve is not None and np.any(steps):
            value, gradient, robot, which = capacity_rows(
                out.links,
                out.routing.T,
                out.coverage.rates,
                out.coverage.grad_rates,
                margin=self.inner.network.router.margin,
                rounds=max(self.options.repair_rounds, 1),
            )
            steps = self.reserve.govern(
                steps,
                value=value,
                gradient=gradient,
                robot=robot,
                constraint=which,
                speed_mps=None if previous is None else measured,  # (its stop: the step's)
                velocity_mps=velocity,
            )
        if self.deadband_m > 0 and self._settled is not None:
            newton = newton_lengths(out.coverage.grad_coverage, out.state.curvature)
            steps = self._deadband(newton, steps, status)
        if lam is not state.multipliers:
            state = dataclasses.replace(state, multipliers=lam)
            inner.state = state
        inner.margins.amend(steps)  # the prediction and latency margin see what was sent
        self._sent_speed = (
            np.sqrt(np.einsum("ij,ij->i", steps, steps)) / self.governor.control_period_s
        )
        self._k += 1
        plan = MotionPlan(steps=steps, status=status)
        # Where the sent steps lead (the inner targets are of the steps it planned).
        targets = out.targets + (steps - out.plan.steps)
        return dataclasses.replace(out, plan=plan, state=state, targets=targets)

    def _deadband(self, newton: np.ndarray, steps: np.ndarray, status: np.ndarray) -> np.ndarray:
        """Mechanism 7: steps of settled robots zeroed (a new array).

        Under localisation noise σ the Newton step ‖M_i⁻¹∇H_i‖ of a robot at its optimum is the
        noise's: measured at σ = 1 mm, 0.5–18 mm at every step, so no robot ever stands still.
        A robot moving for coverage (status MOVED) whose Newton step is below the deadband D
        stops and stays until it exceeds 2D (hysteresis: one noisy step does not restart it);
        recovering and relaying robots are never held. A zero step keeps every constraint."""
        assert self._settled is not None
        length = newton
        coverage = np.asarray(status) == int(MotionStatus.MOVED)
        d = self.deadband_m
        settled = coverage & np.where(self._settled, length < 2.0 * d, length < d)
        self._settled = settled
        if not settled.any():
            return steps
        out = np.array(steps, dtype=float, copy=True)
        out[settled] = 0.0
        return out

    def _uncertain_routes(
        self, out: ControlStep, speed_mps: np.ndarray, seen: np.ndarray | None = None
    ) -> ControlStep:
        """Routes repaired once more, to c_i ≥ m + u_i, u_i the most the position error can
        cost c_i (mechanism 6): each robot is up to e = τ v + kσ from where the controller
        places it (the latency's motion and the localisation margin), so a link's R is off by
        up to |R′| (e_i + e_j), and c_i by u_i = Σ over its links, in and out, of T |R′| (e_i +
        e_j). With a prediction over the latency the routes are carried to the links at the
        ``seen`` positions first (:func:`routes_at`) and repaired there: the step's routes
        are for where the team is while they carry its data. Nothing without latency or
        localisation noise."""
        margins = self.inner.margins
        err = margins.latency_s * np.asarray(speed_mps, dtype=float) + margins.localization_margin_m
        if not np.any(err > 0):
            return out
        lk, T = out.links, out.routing.T
        carried = seen is not None and bool(margins.prediction_weights)
        if carried:
            net = self.inner.network
            lk, T = routes_at(lk, T, seen, net.access_points, net.channel)
        n = lk.n_robots
        e_nodes = np.concatenate([err, np.zeros(lk.n_aps)])
        cost = T * np.abs(lk.derivative) * (e_nodes[lk.src] + e_nodes[lk.dst])
        u = np.bincount(lk.src, weights=cost, minlength=n)
        u += np.bincount(lk.dst, weights=cost, minlength=n + lk.n_aps)[:n]
        router = self.inner.network.router
        rates = out.coverage.rates
        T2, moved = repair_routes(lk, T, rates, margin=router.margin + u, rounds=router.rounds)
        if not moved and not carried:
            return out
        c = constraint(lk, T2, rates)
        status = RoutingStatus.FEASIBLE if (c >= 0.0).all() else RoutingStatus.VIOLATED
        routing = RoutingResult(
            T=T2, lam=out.routing.lam, c=c, status=status, iterations=out.routing.iterations
        )
        return dataclasses.replace(out, links=lk, routing=routing)

    def _hold(
        self,
        x: np.ndarray,
        out: ControlStep,
        steps: np.ndarray,
        held: np.ndarray,
        extra: np.ndarray | None,
    ) -> np.ndarray:
        """The holding robots' steps (:func:`hold`), cut to their safe cells and keep-outs."""
        net = self.inner.network
        new = hold(steps, x, net.access_points, out.links, held)
        changed = (new != steps).any(axis=1)
        if not changed.any():
            return new
        margin = np.zeros(x.shape[0]) if extra is None else np.asarray(extra, dtype=float)
        frac = safe_fraction(
            x, new, out.safe, margin, net.access_points, net.motion.ap_keepout_m + margin
        )
        new[changed] *= frac[changed, None]
        return new

    def _relay(
        self,
        x: np.ndarray,
        out: ControlStep,
        steps: np.ndarray,
        status: np.ndarray,
        extra: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Restoring robots' relay steps, cut to their safe cells and AP keep-outs."""
        net = self.inner.network
        n = x.shape[0]
        # F_i is V_i shrunk by ρ already; the policy's extra margin comes on top (as in the QP).
        margin = np.zeros(n) if extra is None else np.asarray(extra, dtype=float)
        relay = self.restoration.steps(x, out.links, net.access_points, self.governor.step_m)
        frac = safe_fraction(
            x, relay, out.safe, margin, net.access_points, net.motion.ap_keepout_m + margin
        )
        who = self.restoration.restoring & (np.einsum("ij,ij->i", relay, relay) > 0)
        steps = steps.copy()
        status = np.array(status, copy=True)
        steps[who] = relay[who] * frac[who, None]
        status[who] = int(MotionStatus.RECOVERY)
        self.restoration.counts["relay_steps"] += int(np.count_nonzero(who & (frac > 0)))
        return steps, status


def calibrated_stopping(
    scenario: Scenario,
    plan_speed_mps: float,
    deceleration_mps2: float,
    fractions: tuple[float, ...],
) -> tuple[float, float]:
    """Mechanism 8's braking lag τ_b and lead acceleration, m/s²: the largest of
    :func:`covcomm.sim.calibration.stopping_distance` at the given fractions of the planning
    speed (robots brake from every speed up to it)."""
    from covcomm.sim.calibration import stopping_distance

    found = [stopping_distance(scenario, f * plan_speed_mps, deceleration_mps2) for f in fractions]
    return max(r.lag_s for r in found), max(r.acceleration_mps2 for r in found)


def calibrated_kappa(scenario: Scenario, speed_mps: float, fractions: tuple[float, ...]) -> float:
    """κ of :func:`kappa_from_overshoot` from the largest step overshoot of ``scenario``'s robot
    model at the given fractions of the planning speed; the planning speed is α first, then
    α / (1 + κ) of the first round (the larger κ is kept)."""
    from covcomm.sim.calibration import speed_overshoot

    kappa = 0.0
    plan = speed_mps
    for _ in range(2):
        m = max(speed_overshoot(scenario, f * plan).kappa for f in fractions)
        kappa = max(kappa, kappa_from_overshoot(min(m, 0.5)))
        plan = speed_mps / (1.0 + kappa)
    return kappa
