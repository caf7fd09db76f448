"""A scenario mapped into the Robotarium's arena, and the submission folder that runs it there.

:func:`map_scenario` turns any scenario into a *Robotarium scenario*: the same problem, scaled
by ``s`` and offset by ``o`` (``q' = s q + o``) so that the arena's bounding box sits centred in
the Robotarium's x ∈ [−1.6, 1.6], y ∈ [−1, 1] m, as large as fits; lengths scale with it
(channel radii, sensing width, AP positions and radius, density means; covariances by s²), the
density's scale by 1/s² unless it is normalised, so that every rate r_i — and with it the
routing problem and c_i — is the same number as in the source. The robot becomes the
Robotarium's (``gternal``, or ``gritsbot``), the control period its step of 0.033 s (σ keeps its
ratio to αΔt), and the margins become what the Robotarium's collision rule needs:

- ρ' ≥ the larger of the two releases' needs, with both robots' look-ahead d and a tracking
  slack e of 5 mm: V2 (centres shifted 0.025 m forward, 0.135 m) needs
  2ρ' ≥ 0.135 + 2(d − 0.025) + 2e; the older simulator (centres, 0.11 m) 2ρ' ≥ 0.11 + 2d + 2e
  — 0.11 m with d = 0.05; and the scenario's own ρ ≥ body radius + d;
- the AP keep-out ≥ AP radius + body radius + d + e (the APs are virtual on the Robotarium,
  masts in MuJoCo);
- α' = s α, refused above 90 % (the speed margin) of the speed the wheels reach in every
  direction (0.1345 m/s for the GTernal with d = 0.05).

The start is mapped with the rest; a ring start (``robots.positions`` unset) gets the smallest
ring radius ≥ s R whose robots are 2ρ' + 0.02 m apart (the 0.02 m for the drive-in to settle).
Anything that cannot be mapped is refused with one :class:`ScenarioError` line naming the value
and the limit: N > 20, α' too high, a start closer than 2ρ' + 0.02 m, or an arena whose scaled
cells cannot hold the margins (the scenario's own checks, run on the mapped scenario).

:func:`write_submission` writes the folder: ``main.py`` (:mod:`covcomm.export.robotarium_main`),
``submission.json`` (its numbers), ``scenario.toml`` (the mapped scenario, which ``covcomm run``
takes in any world) and the algorithm's modules copied as plain modules
(:func:`~covcomm.export.plain_modules.copy_modules`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from covcomm.export.plain_modules import (
    ALGORITHM_MODULES,
    ROBOTARIUM_LIBRARIES,
    copy_modules,
    rewrite_imports,
)
from covcomm.scenario import (
    BUILTINS,
    Scenario,
    ScenarioError,
    apply_overrides,
    builtin_scenario,
    check_feasible_start,
    dump_toml,
    from_dict,
    to_dict,
)
from covcomm.scenario.schema import _ring_start as ring_start
from covcomm.sim.robotarium_model import PYPI_2020, V2
from covcomm.sim.robotarium_world import release_for

__all__ = [
    "ALGORITHM_MODULES",
    "EXPORT_CONTROLLERS",
    "MAX_ROBOTS",
    "ROBOTARIUM_LIBRARIES",
    "SPEED_MARGIN",
    "Mapping",
    "copy_modules",
    "map_scenario",
    "needed_safety_margin_m",
    "rewrite_imports",
    "write_submission",
]

#: Largest team an export takes (the Robotarium has 22 charger slots; two are left spare).
MAX_ROBOTS = 20
#: α' may use this fraction of the speed the wheels reach in every direction.
SPEED_MARGIN = 0.9
#: Tracking slack of each controlled point allowed in the collision margin, m.
TRACKING_SLACK_M = 0.005
#: Extra spacing of the start beyond 2ρ', m (the drive-in settles within it).
START_SLACK_M = 0.02
#: The Robotarium's step, s.
STEP_S = V2.time_step_s
#: Spacing of the poses the drive-in takes the robots to (V2's own generator's), m.
STAGING_SPACING_M = 0.5
#: ``main.py``'s approach from the staging poses ends when every point is this close to its
#: start, m, or after this long, s.
APPROACH_TOLERANCE_M = 0.005
APPROACH_MAX_S = 90.0


def needed_safety_margin_m(lookahead_m: float, body_radius_m: float) -> float:
    """The smallest ρ the Robotarium's collision rules allow for, m (module docstring)."""
    e = TRACKING_SLACK_M
    v2 = 0.5 * V2.collision_diameter_m + abs(lookahead_m - V2.collision_offset_m) + e
    old = 0.5 * PYPI_2020.collision_diameter_m + abs(lookahead_m - PYPI_2020.collision_offset_m)
    return max(v2, old + e, body_radius_m + lookahead_m)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Mapping:
    """How a scenario was mapped: ``q' = scale · q + offset``.

    Attributes
    ----------
    scale : float
    offset_m : (2,) m
    source : str
        The source scenario's name.
    notes : tuple of str
        What changed beyond the scaling, one line each.
    """

    scale: float
    offset_m: tuple[float, float]
    source: str
    notes: tuple[str, ...]

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map (…, 2) points, m."""
        return self.scale * np.asarray(points, dtype=float) + np.asarray(self.offset_m)


def _remedy_keys() -> tuple[str, ...]:
    """The keys in which the guarded built-in differs from the paper's (its remedies)."""
    paper, guarded = (
        to_dict(builtin_scenario("paper-slow")),
        to_dict(builtin_scenario("guarded-slow")),
    )
    keys = []
    for section, values in guarded.items():
        if isinstance(values, dict):
            keys += [f"{section}.{k}" for k, v in values.items() if paper[section].get(k) != v]
    return tuple(keys)


def _remedies_of(builtin: str) -> Callable[[Scenario], Scenario]:
    def apply(scenario: Scenario) -> Scenario:
        ref = to_dict(builtin_scenario(builtin))
        sets = []
        for key in _remedy_keys():
            section, name = key.split(".")
            sets.append(f"{key}={json.dumps(ref[section][name])}")
        return apply_overrides(scenario, sets)

    return apply


def _robust(scenario: Scenario) -> Scenario:
    from covcomm.teams.robust import robust_scenario

    return robust_scenario(scenario)


#: Team controllers ``--controller`` takes: name → the scenario with that controller's
#: remedies. "paper" is Algorithm 1 as printed (no routing margin, no neighbour protection, no
#: recovery), "guarded" the guarded built-ins' remedies, "robust" the robust controller's
#: settings of its inner (guarded) controller (:func:`covcomm.teams.robust.robust_scenario`);
#: ``main.py`` runs the one the mapped scenario's ``controller`` names. A registered team
#: controller plugs in here by name.
EXPORT_CONTROLLERS: dict[str, Callable[[Scenario], Scenario]] = {
    "paper": _remedies_of("paper-slow"),
    "guarded": _remedies_of("guarded-slow"),
    "robust": _robust,
}
assert {"paper-slow", "guarded-slow"} <= set(BUILTINS)


def _fit(vertices: np.ndarray, margin_m: float) -> tuple[float, np.ndarray]:
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    x0, x1, y0, y1 = V2.boundaries_m
    w, h = hi - lo
    s = min((x1 - x0 - 2 * margin_m) / w, (y1 - y0 - 2 * margin_m) / h)
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    return float(s), centre - s * (lo + hi) / 2


def map_scenario(
    scenario: Scenario,
    *,
    controller: str | None = None,
    robot_overrides: Sequence[str] = (),
) -> tuple[Scenario, Mapping]:
    """The scenario mapped into the Robotarium's arena, and how (module docstring).

    Parameters
    ----------
    scenario : Scenario
        The source, any arena and team.
    controller : str, optional
        A name of :data:`EXPORT_CONTROLLERS`, whose remedies replace the scenario's (default:
        the scenario's own ``controller`` and remedies; a guarded or robust scenario gets its
        controller's remedies, as the testbed's controller applies them).
    robot_overrides : ``robot.KEY=VALUE`` overrides of the mapped scenario (the default robot
        is the source's if it is a Robotarium robot, else ``robot.preset=gternal``).

    Raises
    ------
    ScenarioError
        One line naming the value and its limit.
    """
    if controller is not None:
        if controller not in EXPORT_CONTROLLERS:
            raise ScenarioError(
                f"--controller={controller!r} must be one of {', '.join(EXPORT_CONTROLLERS)}",
                path="controller",
            )
        scenario = EXPORT_CONTROLLERS[controller](scenario)
    else:
        controller = scenario.controller
        if controller not in EXPORT_CONTROLLERS:
            raise ScenarioError(
                f"controller={controller!r} has no Robotarium export (the exported controllers "
                f"are {', '.join(EXPORT_CONTROLLERS)}: choose one with --controller)",
                path="controller",
            )
        if controller != "paper":  # "paper" is Algorithm 1 as the scenario configures it
            scenario = EXPORT_CONTROLLERS[controller](scenario)
    n = scenario.robots.count
    if n > MAX_ROBOTS:
        raise ScenarioError(
            f"robots.count={n} exceeds {MAX_ROBOTS}, the largest team a Robotarium export "
            "takes (22 charger slots)",
            path="robots.count",
        )
    data = to_dict(scenario)
    own = scenario.robot.preset if scenario.robot.preset in ("gritsbot", "gternal") else "gternal"
    robot = apply_overrides(
        builtin_scenario("paper-slow"),
        [f"robot.preset={own}", *robot_overrides, "robot.allow_unsafe_margin=true"],
    ).robot
    try:
        release = release_for(robot.preset)
    except ValueError as e:
        raise ScenarioError(str(e), path="robot.preset") from None
    d, body = robot.lookahead_m, robot.body_radius_m
    rho = needed_safety_margin_m(d, body)
    verts = np.array(scenario.arena.vertices, dtype=float)
    s, offset = _fit(verts, 0.0)
    notes: list[str] = []
    m = scenario.motion
    v_dir = release.speed_every_direction_mps(d)
    alpha = s * m.speed_mps
    limit = SPEED_MARGIN * v_dir
    if alpha > limit * (1 + 1e-9):
        raise ScenarioError(
            f"motion.speed_mps={m.speed_mps:g} maps to {alpha:.4g} m/s (scale {s:.4g}), above "
            f"{limit:.4g} m/s ({SPEED_MARGIN:.0%} of the {v_dir:.4g} m/s the {robot.preset}'s "
            f"wheels reach in every direction with d = {d:g} m); set motion.speed_mps <= "
            f"{math.floor(limit / s * 1e4) / 1e4:g}",
            path="motion.speed_mps",
        )
    _check_cells(verts, s, n, max(rho, s * m.safety_margin_m))
    ratio = m.trust_region_m / (m.speed_mps * m.control_period_s)
    sigma = ratio * alpha * STEP_S
    rho_src = s * m.safety_margin_m
    if rho > rho_src:
        notes.append(
            f"motion.safety_margin_m {rho_src:.4g} -> {rho:.4g} m (the collision rules with "
            f"d = {d:g} m)"
        )
    rho = max(rho, rho_src)
    ap_r = s * scenario.access_points.radius_m
    keepout = max(s * m.ap_keepout_m, ap_r + body + d + TRACKING_SLACK_M)

    def pts(p: Any) -> list[list[float]]:
        return np.round(s * np.asarray(p, dtype=float) + offset, 12).tolist()

    data["name"] = f"{scenario.name}-robotarium"[:128]
    data["controller"] = controller
    data["arena"]["vertices"] = pts(verts)
    dens = data["density"]
    dens["means"] = pts(scenario.density.means)
    dens["covariances"] = (s * s * np.asarray(scenario.density.covariances)).tolist()
    if not scenario.density.normalized:
        dens["scale"] = scenario.density.scale / (s * s)
    data["sensing"]["width_m"] = s * scenario.sensing.width_m
    data["channel"] = {
        "inner_m": s * scenario.channel.inner_m,
        "outer_m": s * scenario.channel.outer_m,
    }
    data["access_points"] = {"positions": pts(scenario.access_points.positions), "radius_m": ap_r}
    data["robot"] = to_dict_robot(robot)
    mot = data["motion"]
    mot.update(
        speed_mps=round(alpha, 12),
        control_period_s=STEP_S,
        trust_region_m=round(sigma, 12),
        safety_margin_m=round(rho, 12),
        ap_keepout_m=round(keepout, 12),
    )
    data["physics"]["timestep_s"] = STEP_S / 20
    rob = data["robots"]
    rob["start_jitter_m"] = s * scenario.robots.start_jitter_m
    need = 2 * rho + START_SLACK_M
    if scenario.robots.positions is not None:
        rob["positions"] = pts(scenario.robots.positions)
        mapped = _build(data)
        sep = _min_separation(mapped.initial_positions())
        if sep < need - 1e-9:
            raise ScenarioError(
                f"robots.positions map to robots {sep:.4g} m apart, less than 2ρ' + "
                f"{START_SLACK_M:g} = {need:.4g} m the Robotarium's collision rule needs "
                "(spread the start)",
                path="robots.positions",
            )
    else:
        radius = s * scenario.robots.ring_radius_m
        aps = np.array(data["access_points"]["positions"], dtype=float)
        while _min_separation(ring_start(aps, n, radius)) < need - 1e-9:
            radius = math.ceil((radius + 0.005) * 200) / 200
        rob["ring_radius_m"] = radius
        mapped = _build(data)
        if abs(radius - s * scenario.robots.ring_radius_m) > 1e-12:
            notes.append(
                f"robots.ring_radius_m {s * scenario.robots.ring_radius_m:.4g} -> {radius:.4g} m "
                f"(robots {need:.3g} m apart)"
            )
    check_feasible_start(mapped)
    return mapped, Mapping(
        scale=s,
        offset_m=(float(offset[0]), float(offset[1])),
        source=scenario.name,
        notes=tuple(notes),
    )


def _check_cells(vertices: np.ndarray, scale: float, n: int, rho_m: float) -> None:
    """Refuse an arena whose scaled cells cannot hold the margin ρ': each cell F_i must keep
    its robot ρ' from every edge, so it holds a disc of radius ρ', and N such cells tile at
    best as hexagons of inradius ρ' (area 2√3 ρ'² each); a strip narrower than 2ρ' holds none.
    """
    from shapely import Polygon

    area = scale * scale * Polygon(vertices).area
    need = n * 2.0 * math.sqrt(3.0) * rho_m * rho_m
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    narrow = scale * float((hi - lo).min())
    if narrow < 2 * rho_m or area < need:
        raise ScenarioError(
            f"arena.vertices map to {area:.4g} m² at most {narrow:.4g} m wide (scale "
            f"{scale:.4g}): {n} cells holding ρ' = {rho_m:.4g} m (the Robotarium's collision "
            f"distance) need {need:.4g} m² and {2 * rho_m:.4g} m of width",
            path="arena.vertices",
        )


def to_dict_robot(robot: Any) -> dict[str, Any]:
    """The ``[robot]`` section of a mapped scenario (the Robotarium's robot, its geometry)."""
    return {
        "preset": robot.preset,
        "lookahead_m": robot.lookahead_m,
        "body_radius_m": robot.body_radius_m,
    }


def _build(data: dict[str, Any]) -> Scenario:
    try:
        return from_dict(data)
    except ScenarioError as e:
        raise ScenarioError(f"in the Robotarium's arena: {e}", path=e.path) from None


def _min_separation(x: np.ndarray) -> float:
    if x.shape[0] < 2:
        return math.inf
    d = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2))
    return float(d[np.triu_indices(x.shape[0], 1)].min())


def staging_poses(scenario: Scenario) -> np.ndarray:
    """Where the Robotarium's drive-in takes the robots, (N, 3) poses: a grid of centres
    :data:`STAGING_SPACING_M` or more apart over the Robotarium's arena (inset by ρ' + d, so
    every point d ahead is ρ' inside it), the grid's slots assigned to the robots so that the
    sum of squared distances to their start points is least, each heading towards its start.

    The drive-in of the Robotarium's V2 simulator did not bring 14 robots onto the packed ring
    start (points 0.24 m apart) within 6000 steps, and reached poses 0.5 m apart (its own
    generator's spacing) in 1650: ``main.py`` takes the robots from these poses to the start
    itself, inside their safe cells (:func:`approach_parameters`).

    Raises
    ------
    ScenarioError
        No such grid holds the team outside the AP keep-outs.
    """
    from scipy.optimize import linear_sum_assignment

    m, n = scenario.motion, scenario.robots.count
    d = scenario.robot.lookahead_m
    x0, x1, y0, y1 = V2.boundaries_m
    inset = m.safety_margin_m + d
    w, h = x1 - x0 - 2 * inset, y1 - y0 - 2 * inset
    aps = scenario.access_points()
    best = None
    for cols in range(1, n + 1):
        for rows in range(1, n + 1):
            if cols * rows < n:
                continue
            gx = np.linspace(x0 + inset, x1 - inset, cols) if cols > 1 else np.array([0.0])
            gy = np.linspace(y0 + inset, y1 - inset, rows) if rows > 1 else np.array([0.0])
            grid = np.array([(a, b) for b in gy for a in gx])
            far = np.sqrt(((grid[:, None] - aps[None]) ** 2).sum(axis=2)).min(axis=1)
            grid = grid[far >= m.ap_keepout_m + d + START_SLACK_M]
            spacing = min(
                w / (cols - 1) if cols > 1 else np.inf, h / (rows - 1) if rows > 1 else np.inf
            )
            if grid.shape[0] >= n and (best is None or spacing > best[0]):
                best = (spacing, grid)
    if best is None or best[0] < STAGING_SPACING_M:
        raise ScenarioError(
            f"robots.count={n}: no grid of start poses {STAGING_SPACING_M:g} m apart fits the "
            "Robotarium's arena outside the AP keep-outs (the drive-in needs them)",
            path="robots.count",
        )
    grid = best[1]
    start = scenario.initial_positions()
    cost = ((grid[:, None, :] - start[None, :, :]) ** 2).sum(axis=2)
    # a path through an AP's keep-out costs as much as crossing the arena twice
    cost += 40.0 * (_segment_ap_distance(grid, start, aps) < m.ap_keepout_m + START_SLACK_M)
    rows_, cols_ = linear_sum_assignment(cost)
    centres = np.empty((n, 2))
    centres[cols_] = grid[rows_]
    to = start - centres
    heading = np.arctan2(to[:, 1], to[:, 0])
    return np.column_stack([centres, heading])


def _segment_ap_distance(a: np.ndarray, b: np.ndarray, aps: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) distance of each segment a_i → b_j to its nearest AP, m."""
    seg = b[None, :, :] - a[:, None, :]
    out = np.full(seg.shape[:2], np.inf)
    for ap in aps:
        rel = ap - a[:, None, :]
        ll = np.maximum((seg * seg).sum(axis=2), 1e-300)
        t = np.clip((rel * seg).sum(axis=2) / ll, 0.0, 1.0)
        gap = rel - t[..., None] * seg
        out = np.minimum(out, np.sqrt((gap * gap).sum(axis=2)))
    return out


def submission_parameters(scenario: Scenario, mapping: Mapping) -> dict[str, Any]:
    """The numbers ``main.py`` reads (``submission.json``); the controller's
    (:func:`~covcomm.export.robotarium_robust.controller_parameters`: for ``robust``, κ
    calibrated on the Robotarium's model here, at export time)."""
    from covcomm.export.robotarium_robust import controller_parameters

    m, r = scenario.motion, scenario.routing
    x = scenario.initial_positions()
    d = scenario.robot.lookahead_m
    staging = staging_poses(scenario)
    dens = scenario.density
    return {
        "source": mapping.source,
        "scenario": scenario.name,
        "mapping": {
            "scale": mapping.scale,
            "offset_m": list(mapping.offset_m),
            "notes": list(mapping.notes),
        },
        "n_robots": scenario.robots.count,
        "duration_s": scenario.run.duration_s,
        "step_s": STEP_S,
        "lookahead_m": d,
        "initial_conditions": np.round(staging, 9).tolist(),
        "approach": {
            "start_m": np.round(x, 12).tolist(),
            "boundaries_m": list(V2.boundaries_m),
            "speed_mps": m.speed_mps,
            "tolerance_m": APPROACH_TOLERANCE_M,
            "max_s": APPROACH_MAX_S,
        },
        "arena_vertices": [list(v) for v in scenario.arena.vertices],
        "density": {
            "weights": list(dens.weights),
            "means": [list(v) for v in dens.means],
            "covariances": [[list(r_) for r_ in c] for c in dens.covariances],
            "scale": dens.scale,
            "normalized": dens.normalized,
        },
        "sensing_width_m": scenario.sensing.width_m,
        "channel": {"inner_m": scenario.channel.inner_m, "outer_m": scenario.channel.outer_m},
        "access_points": [list(p) for p in scenario.access_points.positions],
        "router": {
            "weight": r.weight,
            "rule": r.step_rule,
            "step_size": r.step_size,
            "iterations": r.iterations_per_step,
            "margin": r.margin,
        },
        "motion": {
            "trust_region_m": m.trust_region_m,
            "safety_margin_m": m.safety_margin_m,
            "ap_keepout_m": m.ap_keepout_m,
            "protect_neighbours": m.protect_neighbours,
            "recovery": m.recovery,
        },
        "hessian_min": m.hessian_min,
        "hessian_max": m.hessian_max,
        "resume_threshold": m.resume_threshold,
        "move_tolerance": m.move_tolerance,
        **controller_parameters(scenario),
    }


def write_submission(scenario: Scenario, mapping: Mapping, out_dir: Path) -> list[str]:
    """Write the submission folder (module docstring); the files written."""
    from covcomm.export import robotarium_main

    out_dir.mkdir(parents=True, exist_ok=True)
    files = copy_modules(out_dir)
    main_src = Path(robotarium_main.__file__).read_text(encoding="utf-8")
    (out_dir / "main.py").write_text(main_src, encoding="utf-8")
    params = submission_parameters(scenario, mapping)
    (out_dir / "submission.json").write_text(json.dumps(params, indent=1) + "\n")
    (out_dir / "scenario.toml").write_text(dump_toml(scenario), encoding="utf-8")
    return ["main.py", "submission.json", "scenario.toml", *files]
