"""The paper's motion QP as a safety filter for any policy's velocity command.

Given what the robots perceive at t_k (:meth:`covcomm.network.Network.perceive`: the safe cells
F_i, c_i, ∇c_i, the neighbours' rows) and a desired command u_i, each robot replaces its step
δ_des = u_i Δt by the closest step (least squares) that the paper's QP (eq. 22–24) admits:

    minimise    ½ ‖δ − δ_des‖²
    subject to  u_kᵀ δ ≤ σ cos(π/P)                  (trust polygon: ‖δ‖ ≤ σ ≤ αΔt)
                n_eᵀ (x_i + δ) ≤ b_e − m_i            (x_i + δ ∈ F_i, eq. 20–21)
                ‖x_i + δ − a_k‖ ≥ R_ap + m_i          (AP keep-out, tangent halfspace)
                c_i + ∇_{x_i}c_iᵀ δ ≥ 0               (own linearised constraint, eq. 23)
                c_j + ∇_{x_i}c_jᵀ δ ≥ 0, j ∈ N_i      (the neighbours' rows, always on)

This is :func:`covcomm.motion.plan_steps` with M_i = I and ∇H replaced by δ_des: it maximises
δ_desᵀδ − ½‖δ‖², the same minimiser. In the kinematic world (no inertia) m_i = 0 and nothing
else is added, so a filtered step ends inside F_i exactly (every safety row is tightened by
``motion.tolerance_m``) and 2ρ from every other point.

*A world with inertia* (a finite braking deceleration a: MuJoCo) voids that argument twice: a
robot cannot stop at once, and its point lags a command that changes faster than its wheels
can follow. Measured with the random policy of ``tests/envs/test_safety_filter.py``
(guarded-fast, 20 s): with the rows above and a braking margin v_i²/2a alone, a robot commanded
away from a neighbour while turning at 0.4 m/s kept closing in for 0.15 s, and the points came
within 0.964·2ρ. There the filter also

- shrinks robot i's safe set by m_i = v_i²/2a + ``margin_m`` (v_i its point speed at t_k: the
  guarded controller's braking margin, plus room for the residual tracking error of a robot
  creeping at its boundary);
- limits its step to what it can stop from within the room s_i left to the boundary of that
  shrunk set: ‖δ‖ ≤ z_i with z_i + z_i²/(2 a_c Δt²) = s_i (the inscribed P-gon of radius z_i),
  a_c = a/2 — planned with a_c = a the points still came within 0.9935·2ρ (the tracker lags a
  command decelerating that fast), with a/2 within 0.999997·2ρ, and the 0.1 mm margin of
  :mod:`covcomm.envs` keeps them ≥ 1.001·2ρ.

Semantics, where the paper leaves a choice:

- a robot whose own c_i < 0 (Algorithm 1's test fails) **stands still** (δ = 0), as in the
  paper: standing still keeps x_i ∈ F_i, and the routing layer alone restores c_i ≥ 0;
- a robot found outside F_i or inside a keep-out (possible under real dynamics) steps back
  (the scenario's ``motion.recovery`` rule, always on here): each violated row asks for at most
  σ/2 of improvement per step, and such a robot moves even with c_i < 0, then only with
  ∇c_iᵀδ ≥ 0;
- the neighbours' rows use max(c_j, 0): a neighbour already violating is not made worse (to
  first order);
- an infeasible QP (no step satisfies every row) leaves the robot still.

A filtered command never exceeds σ/Δt ≤ α.

Examples
--------
>>> from covcomm import load_scenario
>>> s = load_scenario("guarded-fast")
>>> f = SafetyFilter.from_scenario(s)
>>> net = f.network
>>> seen = net.perceive(s.initial_positions(), net.initial_state(s.n_robots))
>>> out = f(seen, np.full((s.n_robots, 2), 10.0))  # far too fast, all the same way
>>> bool((np.hypot(*out.velocities.T) <= s.motion.speed_mps).all())
True
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from covcomm.motion import MotionOptions, NeighbourConstraints, plan_steps, trust_polygon
from covcomm.network import AgentState, Network, Perception
from covcomm.numeric import real_array, row_norms

if TYPE_CHECKING:
    from covcomm.scenario import Scenario

__all__ = ["COMMAND_DECELERATION_FRACTION", "FilterResult", "SafetyFilter", "safe_set_room_m"]

#: The speed limit plans with this fraction of the braking deceleration (module docstring).
COMMAND_DECELERATION_FRACTION = 0.5


@dataclass(frozen=True, kw_only=True, eq=False, slots=True)
class FilterResult:
    """What the filter did to one control step's command.

    Attributes
    ----------
    velocities : (N, 2) array, m/s
        The filtered command, δ / Δt.
    desired : (N, 2) array, m/s
        The command asked for.
    status : (N,) int8 array
        :class:`~covcomm.motion.MotionStatus` codes: ``MOVED`` (the QP solved), ``RECOVERY``
        (outside its safe set, stepped back), ``STATIONARY`` (c_i < 0: stands still),
        ``INFEASIBLE`` or ``FAILED`` (stands still).
    correction_mps : (N,) array, m/s
        ‖velocities − desired‖.
    speed_limit_mps : (N,) array, m/s
        The braking-aware speed limit z_i / Δt (∞ without inertia or far from any boundary).
    """

    velocities: np.ndarray
    desired: np.ndarray
    status: np.ndarray
    correction_mps: np.ndarray
    speed_limit_mps: np.ndarray


class SafetyFilter:
    """Replaces a command by the closest one the paper's QP admits (module docstring).

    Configured at construction. Called on a perception (``filter(seen, u)``) it is pure;
    :meth:`step` perceives by itself from positions and carries the routing multipliers λ_i
    from step to step (the dual iteration of eq. 18, one per call: without the carry every
    c_i = −r_i < 0 and every robot stands still), so a loop of one's own needs nothing else::

        f = SafetyFilter.from_scenario(scenario)
        f.reset(scenario.n_robots)
        for _ in range(steps):
            u = f.step(sim.world.positions(), policy(...)).velocities
            sim.step(u)

    Parameters
    ----------
    network : Network
        The team's model: its arena, access points and :class:`~covcomm.motion.MotionOptions`
        (σ, ρ, AP keep-out, solver) are the filter's; :meth:`Network.perceive` gives it the
        cells and constraints it needs.
    control_period_s : float, s
        Δt, to turn commands into steps (eq. 26).
    braking_deceleration_mps2 : float or None
        The world's braking deceleration a (``World.braking_deceleration_mps2``): braking
        margins and the speed limit; None for a world that stops robots at once.
    margin_m : float, m
        With inertia, every safety row is tightened by this much more (≥ 0).
    """

    def __init__(
        self,
        network: Network,
        *,
        control_period_s: float,
        braking_deceleration_mps2: float | None = None,
        margin_m: float = 0.0,
    ) -> None:
        if not control_period_s > 0:
            raise ValueError(f"control_period_s={control_period_s} must be > 0")
        if braking_deceleration_mps2 is not None and not braking_deceleration_mps2 > 0:
            raise ValueError(
                f"braking_deceleration_mps2={braking_deceleration_mps2} must be > 0 or None"
            )
        if not margin_m >= 0:
            raise ValueError(f"margin_m={margin_m} must be >= 0")
        self.network = network
        self.control_period_s = float(control_period_s)
        self.braking_deceleration_mps2 = braking_deceleration_mps2
        self.margin_m = float(margin_m)
        #: The agents' state :meth:`step` carries (the multipliers λ_i); None before reset.
        self.state: AgentState | None = None
        #: What the robots perceived at the last :meth:`step`.
        self.perception: Perception | None = None
        #: The motion options the QP runs with: the network's, with the neighbours' rows and
        #: the recovery rule always on.
        self.options: MotionOptions = replace(
            network.motion, protect_neighbours=True, recovery=True
        )

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        *,
        braking_deceleration_mps2: float | None = None,
        margin_m: float = 0.0,
    ) -> SafetyFilter:
        """The filter of a scenario's network (:func:`covcomm.loop.build_network`)."""
        from covcomm.loop.controller import build_network

        return cls(
            build_network(scenario),
            control_period_s=scenario.motion.control_period_s,
            braking_deceleration_mps2=braking_deceleration_mps2,
            margin_m=margin_m,
        )

    def reset(self, n_robots: int) -> None:
        """Forget the carried multipliers (λ = 0: a new run of ``n_robots``)."""
        self.state = self.network.initial_state(int(n_robots))
        self.perception = None

    def perceive(self, positions: np.ndarray) -> Perception:
        """Perceive at ``positions`` (N, 2) m with the carried multipliers, and carry the
        updated λ on (:meth:`Network.perceive`: cells, rates, one routing iteration)."""
        x = np.asarray(positions, dtype=float)
        if self.state is None or self.state.multipliers.shape[0] != x.shape[0]:
            self.reset(x.shape[0])
        seen = self.network.perceive(x, self.state)
        self.state = replace(self.state, multipliers=seen.routing.lam)
        self.perception = seen
        return seen

    def step(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        *,
        point_speed: np.ndarray | None = None,
    ) -> FilterResult:
        """Perceive at ``positions`` (carrying λ, :meth:`perceive`) and filter ``velocities``.

        Parameters
        ----------
        positions : (N, 2) array, m
            The controlled points at t_k.
        velocities : (N, 2) array, m/s
            The desired command.
        point_speed : (N,) array, m/s, optional
            See :meth:`__call__`.
        """
        return self(self.perceive(positions), velocities, point_speed=point_speed)

    @property
    def max_speed_mps(self) -> float:
        """σ / Δt: no filtered command is faster (the trust polygon is inscribed)."""
        return self.options.trust_region_m / self.control_period_s

    def margins_m(self, point_speed: np.ndarray | None, n_robots: int) -> np.ndarray | None:
        """m_i = v_i²/2a + ``margin_m`` per robot, m (None without inertia)."""
        decel = self.braking_deceleration_mps2
        if decel is None:
            return None
        if point_speed is None:
            return np.full(n_robots, self.margin_m)
        v = _speeds(point_speed, n_robots)
        return v * v / (2.0 * decel) + self.margin_m

    def speed_limits_m(self, perception: Perception, margins_m: np.ndarray | None) -> np.ndarray:
        """The largest step each robot may take, (N,) m (module docstring).

        z(s) = 2s / (1 + √(1 + 2s/b)), b = a_c Δt², solves z + z²/2b = s: a robot that ends
        the step at speed z / Δt can still stop at a_c before the boundary, whichever way it
        moves. s_i is the room to the boundary of the safe set shrunk by ``margins_m``; a robot
        already outside may step up to min(σ/2, 2|s_i|), what its recovery needs. ∞ without
        inertia.
        """
        n = perception.positions.shape[0]
        decel = self.braking_deceleration_mps2
        if decel is None:
            return np.full(n, np.inf)
        room = safe_set_room_m(perception, self.network.access_points, self.options.ap_keepout_m)
        room -= self.options.tolerance_m
        if margins_m is not None:
            room -= margins_m
        b = COMMAND_DECELERATION_FRACTION * decel * self.control_period_s**2
        inside = np.maximum(room, 0.0)
        limit = 2.0 * inside / (1.0 + np.sqrt(1.0 + 2.0 * inside / b))
        out = room < 0
        limit[out] = np.minimum(
            0.5 * self.options.trust_region_m, 2.0 * -room[out] + self.options.tolerance_m
        )
        return limit

    def __call__(
        self,
        perception: Perception,
        velocities: np.ndarray,
        *,
        point_speed: np.ndarray | None = None,
    ) -> FilterResult:
        """Filter one step's command.

        Parameters
        ----------
        perception : Perception
            What the robots perceived at t_k (from this filter's network or one configured
            alike).
        velocities : (N, 2) array, m/s
            The desired command.
        point_speed : (N,) array, m/s, optional
            The points' speeds at t_k, for the braking margins (None: at rest).

        Returns
        -------
        FilterResult
        """
        x = perception.positions
        n = x.shape[0]
        u = real_array(velocities, "velocities")
        if u.shape != (n, 2):
            raise ValueError(f"velocities must be ({n}, 2), got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("velocities must be finite")
        if point_speed is not None:
            _speeds(point_speed, n)  # checked even where no braking margin reads it
        dt = self.control_period_s
        margins = self.margins_m(point_speed, n)
        rows = self.network.neighbour_constraints(perception)
        limit = self.speed_limits_m(perception, margins)
        slow = np.flatnonzero(limit < self.options.trust_region_m)
        if slow.size:
            # ‖δ_i‖ ≤ z_i as the inscribed regular polygon: rows z_i cos(π/P) − u_kᵀδ ≥ 0.
            normals, offsets = trust_polygon(1.0, self.options.polygon_sides)
            sides = normals.shape[0]
            rows = NeighbourConstraints(
                robot=np.concatenate([rows.robot, np.repeat(slow, sides)]),
                value=np.concatenate([rows.value, np.repeat(limit[slow] * offsets[0], sides)]),
                gradient=np.concatenate([rows.gradient, -np.tile(normals, (slow.size, 1))]),
            )
        routing = perception.routing
        plan = plan_steps(
            positions=x,
            grad_coverage=u * dt,  # maximise δ_desᵀδ − ½‖δ‖²: min ½‖δ − δ_des‖²
            curvature=np.broadcast_to(np.eye(2), (n, 2, 2)),
            constraint=routing.c,
            grad_constraint=perception.grad_constraint,
            allowed=routing.c >= 0.0,
            safe=perception.safe,
            access_points=self.network.access_points,
            options=self.options,
            neighbours=rows,
            extra_margin_m=margins,
        )
        out = plan.steps / dt
        return FilterResult(
            velocities=out,
            desired=u.copy(),
            status=plan.status,
            correction_mps=row_norms(out - u),
            speed_limit_mps=limit / dt,
        )


def safe_set_room_m(
    perception: Perception, access_points: np.ndarray, keepout_m: float
) -> np.ndarray:
    """(N,) distance of each point to the boundary of its safe set — F_i less the AP
    keep-outs of radius ``keepout_m`` — in m, < 0 outside (a new array)."""
    x = perception.positions
    room = perception.safe.slack(x)
    if access_points.size:
        gap = row_norms(x[:, None, :] - access_points[None, :, :]) - keepout_m
        room = np.minimum(room, gap.min(axis=1))
    return room


def _speeds(point_speed: object, n_robots: int) -> np.ndarray:
    """``point_speed`` as (N,) speeds, m/s, each finite and ≥ 0 (a NaN or infinite speed
    would make every braking margin NaN or infinite and stop every robot)."""
    v = real_array(point_speed, "point_speed")
    if v.shape != (n_robots,):
        raise ValueError(f"point_speed must be ({n_robots},), got shape {v.shape}")
    bad = ~(np.isfinite(v) & (v >= 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"point_speed[{i}]={v[i]} must be a finite speed >= 0 m/s")
    return v
