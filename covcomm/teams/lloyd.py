"""``lloyd`` and ``lloyd-filtered``: the classical coverage baseline, blind and filtered.

``lloyd`` is the gradient law of Cortés, Martínez, Karataş and Bullo (2004, "Coverage control
for mobile sensing networks", IEEE T-RA 20(2)) for the centroidal Voronoi objective: every robot
moves toward the centroid C_i of its Voronoi cell V_i under the density φ,

    u_i = sat_α(k (C_i − x_i)),   C_i = ∫_{V_i} q φ(q) dq / ∫_{V_i} φ(q) dq,

with the speed saturated at α (the scenario's ``motion.speed_mps``) and gain k
(:data:`LLOYD_GAIN_PER_S`). It knows nothing of the radio: it routes nothing, and the testbed
scores its c_i with the routes of its routing reference (:mod:`covcomm.loop.score`), the best
any routing could do at the positions Lloyd chose; with ``[traffic] enabled`` its packets ride
those routes (:mod:`covcomm.loop.traffic`). Nor does it know ρ, the AP masts or the
robots' inertia: its points stay in their own Voronoi cells (so apart) only in the limit Δt → 0.

``lloyd-filtered`` sends the same command through the paper's QP used as a safety and
communication filter (:class:`covcomm.safety_filter.SafetyFilter`: the safe cells F_i, the AP
keep-outs, the trust region, the own and the neighbours' linearised routing constraints, the
multipliers carried from step to step; in a world with inertia, braking margins and a
braking-aware speed limit). Its routes are the filter's dual iteration with the guarded
controller's routing margin and iterations.

The centroids come from a collapsed Gauss product rule on the fan of triangles from each robot
to its cell's edges (:func:`centroids`: 8 × 8 points per triangle; φ is a smooth mixture, so
this is exact to round-off for cells smaller than its scale).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from covcomm.geometry import Tessellation, voronoi
from covcomm.motion import MotionPlan
from covcomm.network import ControlStep
from covcomm.safety_filter import SafetyFilter
from covcomm.teams import register

if TYPE_CHECKING:
    from covcomm.arena import Arena
    from covcomm.density import GaussianMixture
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World, WorldStepReport

__all__ = ["LLOYD_GAIN_PER_S", "FilteredLloydController", "LloydController", "centroids"]

#: k of u = sat_α(k (C − x)), 1/s: a robot 1 cm from its centroid closes in at 1 cm/s.
LLOYD_GAIN_PER_S = 1.0
#: With inertia the filter's rows are tightened by this much more, m (as :mod:`covcomm.envs`).
_INERTIAL_MARGIN_M = 1e-4

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
# Collapsed (Duffy) product rule on the triangle (0, e0, e1): q = u e0 + u v (e1 − e0).
_U = np.repeat(0.5 * (_GL_X + 1.0), _GL_X.size)
_V = np.tile(0.5 * (_GL_X + 1.0), _GL_X.size)
_W = 0.25 * np.outer(_GL_W, _GL_W).ravel() * _U


def centroids(tess: Tessellation, density: GaussianMixture) -> tuple[np.ndarray, np.ndarray]:
    """Mass and centroid of every Voronoi cell under φ.

    Parameters
    ----------
    tess : Tessellation
    density : GaussianMixture

    Returns
    -------
    mass : (N,) ∫_{V_i} φ
    centroid : (N, 2) m, ∫_{V_i} q φ / ∫_{V_i} φ

    Examples
    --------
    Two robots in the square [0, 2]² under a flat density: the two halves' centres.

    >>> from covcomm.arena import Arena
    >>> from covcomm.density import GaussianMixture
    >>> flat = GaussianMixture([1.0], [[1.0, 1.0]], [[[1e14, 0], [0, 1e14]]])
    >>> x = np.array([[0.5, 1.0], [1.5, 1.0]])
    >>> mass, c = centroids(voronoi(x, Arena.square(2.0)), flat)
    >>> c.round(12).tolist()
    [[0.5, 1.0], [1.5, 1.0]]
    """
    x = tess.positions
    n = x.shape[0]
    cell = tess.edge_cell
    apex = x[cell]
    e0 = tess.edge_start - apex
    e1 = tess.edge_end - apex
    jac = np.abs(e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0])
    pts = (
        apex[:, None, :]
        + _U[None, :, None] * e0[:, None, :]
        + (_U * _V)[None, :, None] * (e1 - e0)[:, None, :]
    )
    w = density(pts) * (_W[None, :] * jac[:, None])
    mass = np.bincount(cell, weights=w.sum(axis=1), minlength=n)
    moment = np.einsum("tp,tpi->ti", w, pts)
    first = np.stack(
        [
            np.bincount(cell, weights=moment[:, 0], minlength=n),
            np.bincount(cell, weights=moment[:, 1], minlength=n),
        ],
        axis=1,
    )
    safe_mass = np.where(mass > 0, mass, 1.0)
    return mass, np.where((mass > 0)[:, None], first / safe_mass[:, None], x)


def _saturated(command: np.ndarray, speed_mps: float) -> np.ndarray:
    """Each row scaled down to at most ``speed_mps`` (direction kept)."""
    norm = np.sqrt(np.einsum("ij,ij->i", command, command))
    scale = np.minimum(1.0, speed_mps / np.maximum(norm, 1e-300))
    return command * scale[:, None]


@register("lloyd")
class LloydController:
    """Move toward the φ-centroid of the Voronoi cell, saturated at α (module docstring).

    Parameters
    ----------
    arena : Arena
    density : GaussianMixture
    speed_mps : float, m/s
        α.
    control_period_s : float, s
        Δt.
    gain_per_s : float, 1/s
        k.
    """

    def __init__(
        self,
        arena: Arena,
        density: GaussianMixture,
        *,
        speed_mps: float,
        control_period_s: float,
        gain_per_s: float = LLOYD_GAIN_PER_S,
    ) -> None:
        if not speed_mps > 0 or not control_period_s > 0 or not gain_per_s > 0:
            raise ValueError(
                f"speed_mps={speed_mps}, control_period_s={control_period_s} and "
                f"gain_per_s={gain_per_s} must be > 0"
            )
        self.arena = arena
        self.density = density
        self.speed_mps = float(speed_mps)
        self.control_period_s = float(control_period_s)
        self.gain_per_s = float(gain_per_s)

    @classmethod
    def from_scenario(cls, scenario: Scenario, world: World) -> LloydController:  # noqa: ARG003
        """The scenario's arena, density, α and Δt."""
        return cls(
            scenario.arena(),
            scenario.density(),
            speed_mps=scenario.motion.speed_mps,
            control_period_s=scenario.motion.control_period_s,
        )

    def reset(self, n_robots: int) -> None:
        """Nothing to forget: the law has no state."""

    def command(self, positions: np.ndarray, tess: Tessellation | None = None) -> np.ndarray:
        """u_i = sat_α(k (C_i − x_i)), (N, 2) m/s."""
        if tess is None:
            tess = voronoi(np.asarray(positions, dtype=float), self.arena)
        _, c = centroids(tess, self.density)
        return _saturated(self.gain_per_s * (c - tess.positions), self.speed_mps)

    def plan(
        self,
        positions: np.ndarray,
        *,
        previous: WorldStepReport | None,  # noqa: ARG002
        timings: dict[str, float] | None = None,  # noqa: ARG002
    ) -> np.ndarray:
        """The steps δ_i = u_i Δt, (N, 2) m (bare steps: it routes nothing)."""
        return self.command(positions) * self.control_period_s


@register("lloyd-filtered")
class FilteredLloydController:
    """Lloyd's command through the paper's QP as a safety and communication filter.

    Parameters
    ----------
    lloyd : LloydController
    safety_filter : SafetyFilter
        It carries the routing multipliers.
    """

    def __init__(self, lloyd: LloydController, safety_filter: SafetyFilter) -> None:
        self.lloyd = lloyd
        self.filter = safety_filter

    @classmethod
    def from_scenario(cls, scenario: Scenario, world: World) -> FilteredLloydController:
        """Lloyd of the scenario, and the filter of its network with the guarded controller's
        routing (:func:`~covcomm.teams.guarded.guarded_scenario`: margin and five primal–dual
        iterations per step — with the paper's one iteration and no margin c_i hovers at 0
        from below and the filter holds every robot still) and the world's braking
        deceleration (None in the kinematic world)."""
        from covcomm.teams.guarded import guarded_scenario

        decel = world.braking_deceleration_mps2
        return cls(
            LloydController.from_scenario(scenario, world),
            SafetyFilter.from_scenario(
                guarded_scenario(scenario),
                braking_deceleration_mps2=decel,
                margin_m=0.0 if decel is None else _INERTIAL_MARGIN_M,
            ),
        )

    def reset(self, n_robots: int) -> None:
        self.filter.reset(n_robots)

    def plan(
        self,
        positions: np.ndarray,
        *,
        previous: WorldStepReport | None,
        timings: dict[str, float] | None = None,  # noqa: ARG002
    ) -> ControlStep:
        f = self.filter
        seen = f.perceive(positions)
        desired = self.lloyd.command(seen.positions, seen.tessellation)
        speed = None if previous is None else previous.point_speed
        out = f(seen, desired, point_speed=speed)
        steps = out.velocities * f.control_period_s
        return ControlStep.acting_on(
            seen,
            plan=MotionPlan(steps=steps, status=out.status),
            targets=seen.positions + steps,
            state=f.state,
        )
