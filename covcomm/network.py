"""Algorithm 1 for the whole team: the per-robot agents' state and one network control step.

At t_k every robot i, from its own measured position and what its neighbours send it
(positions of Voronoi neighbours; λ_j and T_ji of communication neighbours):

1. builds its Voronoi cell V_i and safe cell F_i (eq. 19–21);
2. computes r_i, ∇_{x_i}H and ∇_{x_i}r_i over V_i (eq. 5, 27, 29);
3. runs the primal–dual routing iteration (eq. 17–18) on its links;
4. if c_i ≥ 0 (Algorithm 1, line 3; optionally with hysteresis) solves its motion QP
   (eq. 22–24) and moves toward x_i(t_{k+1}) (eq. 26); otherwise stays still.

The simulator runs all agents at once, vectorised; `AgentState` holds each robot's private
state as rows (λ_i, the BFGS matrix M_i, the last gradient and position, whether it moved).
Locality — robot i's decision depends on nothing beyond its neighbourhood — is checked in
``tests/covcomm/test_network.py``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from covcomm.arena import Arena
from covcomm.channel import Channel, Links, links
from covcomm.coverage import Coverage, evaluate
from covcomm.density import GaussianMixture, Sensing
from covcomm.geometry import SafeCells, Tessellation, safe_cells, voronoi
from covcomm.motion import (
    MotionOptions,
    MotionPlan,
    MotionStatus,
    NeighbourConstraints,
    bfgs_update,
    clamp_eigenvalues,
    plan_steps,
)
from covcomm.routing import (
    DualRouter,
    RoutingResult,
    constraint_gradient,
    neighbour_constraint_gradient,
)

if TYPE_CHECKING:
    from covcomm.comms.report import CommsReport

__all__ = ["AgentState", "ControlStep", "Network", "Perception"]

#: Up to this many robot pairs N² the neighbour rows are summed in a dense (N², 2) table
#: (N ≤ 64); above, np.unique over the pair keys.
_DENSE_PAIRS_MAX = 4096


@dataclass(frozen=True, eq=False)
class AgentState:
    """Private state of every agent, one row per robot.

    Attributes
    ----------
    multipliers : (N,) λ_i ≥ 0
    curvature : (N, 2, 2) M_i, the damped BFGS model of −∇²_{x_i}H
    last_gradient : (N, 2) ∇_{x_i}H at the previous step (NaN before the first)
    last_position : (N, 2) x_i at the previous step (NaN before the first)
    moving : (N,) bool, whether the robot moved at the previous step
    """

    multipliers: np.ndarray
    curvature: np.ndarray
    last_gradient: np.ndarray
    last_position: np.ndarray
    moving: np.ndarray

    @classmethod
    def initial(cls, n_robots: int, *, curvature: float = 1.0) -> AgentState:
        """λ = 0, M_i = ``curvature`` · I, no history."""
        return cls(
            multipliers=np.zeros(n_robots),
            curvature=np.repeat(curvature * np.eye(2)[None], n_robots, axis=0),
            last_gradient=np.full((n_robots, 2), np.nan),
            last_position=np.full((n_robots, 2), np.nan),
            moving=np.ones(n_robots, dtype=bool),
        )

    def agent(self, i: int) -> dict[str, np.ndarray]:
        """Robot i's own state (copies)."""
        return {
            "multiplier": np.array(self.multipliers[i]),
            "curvature": self.curvature[i].copy(),
            "last_gradient": self.last_gradient[i].copy(),
            "last_position": self.last_position[i].copy(),
            "moving": np.array(self.moving[i]),
        }


@dataclass(frozen=True, kw_only=True, eq=False, slots=True)
class Perception:
    """What the robots know at t_k before they plan (steps 1–3 of Algorithm 1).

    Attributes
    ----------
    positions : (N, 2) m, as measured
    tessellation, safe : Voronoi cells V_i and safe cells F_i (eq. 19–21)
    coverage : H, r_i and their gradients (eq. 4, 5, 27, 29)
    links : the communication graph (R_ij > 0)
    routing : T after this step's primal–dual update, λ, c_i (eq. 8, 17, 18)
    grad_constraint : (N, 2) ∇_{x_i}c_i
    """

    positions: np.ndarray
    tessellation: Tessellation
    safe: SafeCells
    coverage: Coverage
    links: Links
    routing: RoutingResult
    grad_constraint: np.ndarray


@dataclass(frozen=True, eq=False)
class ControlStep:
    """Everything one control step computed (for monitors, traces and tests).

    ``comms`` is None for the paper's controller; the message-passing controller
    (:class:`covcomm.comms.MessageController`) reports there what was sent, lost and heard,
    the faults, and the packet traffic. Its ``coverage``, ``links`` and ``routing`` are then the
    team's true H, r_i and links and the true c_i of the routes the robots chose; what each
    robot believed is in ``comms``.
    """

    tessellation: Tessellation
    safe: SafeCells
    coverage: Coverage
    links: Links
    routing: RoutingResult
    grad_constraint: np.ndarray
    plan: MotionPlan
    targets: np.ndarray
    state: AgentState
    comms: CommsReport | None = None

    @property
    def constraint(self) -> np.ndarray:
        return self.routing.c

    @classmethod
    def acting_on(
        cls, seen: Perception, *, plan: MotionPlan, targets: np.ndarray, state: AgentState
    ) -> ControlStep:
        """The step that acted on ``seen`` (step 4 of Algorithm 1, or any policy's)."""
        return cls(
            tessellation=seen.tessellation,
            safe=seen.safe,
            coverage=seen.coverage,
            links=seen.links,
            routing=seen.routing,
            grad_constraint=seen.grad_constraint,
            plan=plan,
            targets=targets,
            state=state,
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class Network:
    """The team's controller: geometry, coverage, routing and motion for all agents.

    Parameters
    ----------
    arena, density, sensing, channel : the problem model
    access_points : (K, 2) m
    router : DualRouter
    motion : MotionOptions
    hessian_min, hessian_max : eigenvalue clamp of the BFGS model M_i, 1/1
    resume_threshold : a robot that was stationary moves again only once c_i ≥ this
        (0 is the paper's Algorithm 1; > 0 is hysteresis against stop–go chatter)
    move_tolerance : the move test is c_i ≥ −this (0 is the paper's; beyond it, a robot held
        at c_i = 0 from below by the dual iteration's residual is not frozen by it; its own row
        max(c_i, 0) + ∇c_iᵀδ ≥ 0 lets it only keep or raise c_i)
    """

    arena: Arena
    density: GaussianMixture
    sensing: Sensing
    channel: Channel
    access_points: np.ndarray
    router: DualRouter
    motion: MotionOptions
    hessian_min: float = 1e-2
    hessian_max: float = 1e2
    resume_threshold: float = 0.0
    move_tolerance: float = 0.0

    def __post_init__(self) -> None:
        ap = np.asarray(self.access_points, dtype=float).reshape(-1, 2)
        object.__setattr__(self, "access_points", ap)
        if not 0 < self.hessian_min <= self.hessian_max:
            raise ValueError(
                f"hessian_min={self.hessian_min} and hessian_max={self.hessian_max} must "
                "satisfy 0 < hessian_min <= hessian_max"
            )

    def initial_state(self, n_robots: int) -> AgentState:
        c0 = float(np.clip(1.0, self.hessian_min, self.hessian_max))
        return AgentState.initial(n_robots, curvature=c0)

    def perceive(
        self,
        positions: np.ndarray,
        state: AgentState,
        *,
        timings: dict[str, float] | None = None,
    ) -> Perception:
        """What the robots know at t_k before they plan: steps 1–3 of Algorithm 1.

        Cells (eq. 19–21), coverage and rates (eq. 5, 27, 29), one routing update
        (eq. 17–18) from the multipliers in ``state``, and ∇_{x_i}c_i.

        Parameters
        ----------
        positions : (N, 2) m
        state : AgentState
        timings : if given, wall-clock seconds of ``geometry``, ``coverage`` and ``routing``
        """
        clock = time.perf_counter
        t0 = clock()
        x = np.asarray(positions, dtype=float)
        tess = voronoi(x, self.arena)
        safe = safe_cells(tess, self.arena, self.motion.safety_margin_m)
        t1 = clock()
        cov = evaluate(tess, self.density, self.sensing)
        t2 = clock()
        lk = links(x, self.access_points, self.channel)
        # The unchecked fast paths: every input is built by the layers above.
        routing = self.router.step(lk, cov.rates, state.multipliers, check=False)
        grad_c = constraint_gradient(lk, routing.T, check=False) - cov.grad_rates
        if timings is not None:
            timings["geometry"] = t1 - t0
            timings["coverage"] = t2 - t1
            timings["routing"] = clock() - t2
        return Perception(
            positions=x,
            tessellation=tess,
            safe=safe,
            coverage=cov,
            links=lk,
            routing=routing,
            grad_constraint=grad_c,
        )

    def step(
        self,
        positions: np.ndarray,
        state: AgentState,
        *,
        extra_margin_m: np.ndarray | None = None,
        timings: dict[str, float] | None = None,
    ) -> ControlStep:
        """One control step of Algorithm 1 at measured positions x(t_k).

        Parameters
        ----------
        positions : (N, 2) m
        state : AgentState from the previous step (or `initial_state`)
        extra_margin_m : (N,) m, optional braking margin added to ρ and the AP keep-out
        timings : if given, wall-clock seconds of the phases ``geometry``, ``coverage``,
            ``routing`` and ``motion`` are written into it

        Returns
        -------
        ControlStep, whose ``state`` is the agents' state for the next step.
        """
        seen = self.perceive(positions, state, timings=timings)
        t3 = time.perf_counter()
        neighbours = self.neighbour_constraints(seen) if self.motion.protect_neighbours else None
        plan, new_state = self.act(
            seen.positions,
            state,
            grad_coverage=seen.coverage.grad_coverage,
            constraint=seen.routing.c,
            multipliers=seen.routing.lam,
            grad_constraint=seen.grad_constraint,
            safe=seen.safe,
            neighbours=neighbours,
            extra_margin_m=extra_margin_m,
        )
        if timings is not None:
            timings["motion"] = time.perf_counter() - t3
        return ControlStep.acting_on(
            seen, plan=plan, targets=seen.positions + plan.steps, state=new_state
        )

    def act(
        self,
        positions: np.ndarray,
        state: AgentState,
        *,
        grad_coverage: np.ndarray,
        constraint: np.ndarray,
        multipliers: np.ndarray,
        grad_constraint: np.ndarray,
        safe: SafeCells,
        neighbours: NeighbourConstraints | None,
        extra_margin_m: np.ndarray | None = None,
        frozen: np.ndarray | None = None,
    ) -> tuple[MotionPlan, AgentState]:
        """Step 4 of Algorithm 1 from what each robot knows: BFGS update, the move test
        c_i ≥ 0, the motion QPs (eq. 22–24), and the agents' next state.

        Parameters
        ----------
        positions : (N, 2) m
        state : AgentState of the previous step
        grad_coverage : (N, 2) ∇_{x_i}H as robot i computes it
        constraint : (N,) c_i as robot i computes it (after its routing update)
        multipliers : (N,) λ_i after the dual update
        grad_constraint : (N, 2) ∇_{x_i}c_i
        safe : SafeCells, F_i
        neighbours : the protection rows, or None
        extra_margin_m : (N,) m, optional braking margin
        frozen : (N,) bool, optional
            Robots that cannot move (failed): they stay, whatever their QP says.
        """
        x = positions
        # Curvature model from the last step actually taken.
        curvature = state.curvature
        have = np.isfinite(state.last_position[:, 0])
        if have.all():  # every robot has a last step (after the first): no masks needed
            curvature = bfgs_update(
                curvature,
                x - state.last_position,
                grad_coverage - state.last_gradient,
                lo=self.hessian_min,
                hi=self.hessian_max,
            )
        elif have.any():
            s = np.where(have[:, None], x - state.last_position, 0.0)
            y = np.where(have[:, None], grad_coverage - state.last_gradient, 0.0)
            curvature = bfgs_update(curvature, s, y, lo=self.hessian_min, hi=self.hessian_max)
        else:
            curvature = clamp_eigenvalues(curvature, self.hessian_min, self.hessian_max)

        floor = -self.move_tolerance
        if self.resume_threshold == 0.0:
            allowed = constraint >= floor
        else:
            allowed = constraint >= np.where(state.moving, floor, self.resume_threshold)
        plan = plan_steps(
            positions=x,
            grad_coverage=grad_coverage,
            curvature=curvature,
            constraint=constraint,
            grad_constraint=grad_constraint,
            allowed=allowed,
            safe=safe,
            access_points=self.access_points,
            options=self.motion,
            neighbours=neighbours,
            extra_margin_m=extra_margin_m,
        )
        if frozen is not None and frozen.any():
            steps, status = plan.steps.copy(), plan.status.copy()
            steps[frozen] = 0.0
            status[frozen] = MotionStatus.STATIONARY
            plan = MotionPlan(steps=steps, status=status)
        new_state = AgentState(  # every field is new: the constructor, not replace()
            multipliers=multipliers,
            curvature=curvature,
            last_gradient=grad_coverage,
            last_position=x,
            moving=plan.moving,
        )
        return plan, new_state

    def neighbour_constraints(self, seen: Perception) -> NeighbourConstraints:
        """The guarded protection rows of every robot: its neighbours' linearised c_j."""
        return self._neighbour_rows(seen.tessellation, seen.coverage, seen.links, seen.routing)

    @staticmethod
    def _neighbour_rows(
        tess: Tessellation, cov: Coverage, lk: Links, routing: RoutingResult
    ) -> NeighbourConstraints:
        """Rows c_j + ∇_{x_i}c_jᵀδ ≥ 0 for every communication or Voronoi neighbour j of i.

        ∇_{x_i}c_j = (T_ji − T_ij) R'(d_ij)(x_i − x_j)/d_ij − ∂r_j/∂x_i.
        """
        n = tess.n_robots
        sh = tess.shared
        key_cell = tess.edge_cell[sh].astype(np.int64) * n + tess.edge_other[sh]
        if n * n <= _DENSE_PAIRS_MAX:
            # Dense (N², ·) tables: T_ji read from a pair table instead of a searchsorted
            # reverse index, and all pair sums in one bincount (the same per-pair sums in the
            # same order as np.unique + bincount, without unique's sort).
            rr = (lk.dst < n).nonzero()[0]
            src, dst, t_rr = lk.src[rr], lk.dst[rr], routing.T[rr]
            key_link = src.astype(np.int64) * n + dst
            pair_t = np.zeros(n * n)
            pair_t[key_link] = t_rr
            wgt = (pair_t[dst * n + src] - t_rr) * lk.derivative[rr]
            link_grad = wgt[:, None] * lk.unit[rr]
            key = np.concatenate([key_link, key_cell])
            contrib = np.concatenate([link_grad, -cov.edge_cross[sh]])
            keys = np.bincount(key, minlength=n * n).nonzero()[0]
            sums = np.bincount(
                np.concatenate([key + key, key + key + 1]),
                weights=np.concatenate([contrib[:, 0], contrib[:, 1]]),
                minlength=2 * n * n,
            )
            grad = sums.reshape(n * n, 2)[keys]
        else:
            rr = lk.dst < n
            link_grad = neighbour_constraint_gradient(lk, routing.T, check=False)[rr]
            key_link = lk.src[rr].astype(np.int64) * n + lk.dst[rr]
            keys, inverse = np.unique(np.concatenate([key_link, key_cell]), return_inverse=True)
            contrib = np.concatenate([link_grad, -cov.edge_cross[sh]])
            grad = np.stack(
                [
                    np.bincount(inverse, weights=contrib[:, 0], minlength=keys.size),
                    np.bincount(inverse, weights=contrib[:, 1], minlength=keys.size),
                ],
                axis=1,
            )
        i, j = keys // n, keys % n
        return NeighbourConstraints(robot=i, value=routing.c[j], gradient=grad)
