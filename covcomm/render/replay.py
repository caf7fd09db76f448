"""A run directory's recorded trajectory, as the poses a video shows at each frame.

Reads ``scenario.toml`` and ``timeseries.npz`` of a run directory (complete or interrupted: the
rows that were recorded) and gives, for every recorded step k at time ``t[k]``, the controlled
points, the robots' headings and chassis centres and whether each robot moved.

- **MuJoCo runs** record ``headings`` (S, N); the chassis centre is placed so that the look-ahead
  point lands on the recorded point, ``c = p − d (cos θ, sin θ)`` with the scenario's
  ``robot.lookahead_m`` = d. Row k of every array is taken as the state at ``t[k]``.
- **Kinematic runs** have no headings: a robot is drawn centred on its point, heading along its
  motion ``targets[k] − positions[k]`` (the next row's point where ``targets`` is missing), and
  keeps its last heading while it stands still (the scenario's start heading until it first
  moves).

No MuJoCo here: this is plain numpy on the recorded arrays.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covcomm.scenario import Scenario, ScenarioError, load_scenario

__all__ = ["Replay", "closest_pairs", "frame_rows", "kinematic_headings", "load_replay"]

#: The arrays of ``timeseries.npz`` a replay reads (``t`` and ``positions`` required).
_ARRAYS = ("t", "positions", "targets", "headings", "moving", "coverage", "phi_mass")
_ARRAYS += ("constraint", "min_point_separation")
#: A point that moved less than this (m) in a step keeps its heading.
STILL_M = 1e-9


@dataclass(frozen=True, eq=False)
class Replay:
    """The recorded trajectory of one run.

    Attributes
    ----------
    run_dir : Path
    scenario : Scenario
        The fully resolved scenario of the run.
    world : "mujoco" or "kinematic"
        ``"mujoco"`` when the run recorded ``headings``.
    t : (S,) s
        Time of each recorded step.
    positions : (S, N, 2) m
        Controlled (look-ahead) points at ``t``.
    headings : (S, N) rad
        Chassis headings at ``t`` (recorded, or reconstructed for kinematic runs).
    centres : (S, N, 2) m
        Chassis centres to draw at ``t``.
    moving : (S, N) bool or None
        Whether each robot took a motion step at ``t`` (None if not recorded).
    coverage_ratio : (S,) or None
        H / ∫_A φ at ``t`` (None if ``coverage`` or ``phi_mass`` is not recorded).
    separation : (S,) m or None
        Smallest distance between two controlled points during the interval from ``t``
        (``min_point_separation``), else the closest pair of ``positions`` at ``t``; inf for
        one robot.
    violation : (S,) or None
        max_i max(0, −c_i) at ``t`` (None if ``constraint`` is not recorded).
    """

    run_dir: Path
    scenario: Scenario
    world: str
    t: np.ndarray
    positions: np.ndarray
    headings: np.ndarray
    centres: np.ndarray
    moving: np.ndarray | None
    coverage_ratio: np.ndarray | None = None
    separation: np.ndarray | None = None
    violation: np.ndarray | None = None

    @property
    def steps(self) -> int:
        """S, recorded steps."""
        return int(self.t.shape[0])

    @property
    def n_robots(self) -> int:
        """N."""
        return int(self.positions.shape[1])


def kinematic_headings(
    positions: np.ndarray, targets: np.ndarray | None, start: np.ndarray
) -> np.ndarray:
    """Headings of point robots: along each step's motion, kept while a robot stands still.

    Parameters
    ----------
    positions : (S, N, 2) m
    targets : (S, N, 2) m or None
        Where each step sends each point; None: the next row's point (the last row keeps the
        heading before it).
    start : (N,) rad
        Heading before the first motion.

    Returns
    -------
    (S, N) rad

    Examples
    --------
    >>> p = np.array([[[0.0, 0.0]], [[0.0, 0.0]], [[0.0, 1.0]]])
    >>> kinematic_headings(p, None, np.array([0.5])).round(4).tolist()
    [[0.5], [1.5708], [1.5708]]
    """
    p = np.asarray(positions, dtype=float)
    if targets is None:
        step = np.zeros_like(p)
        step[:-1] = p[1:] - p[:-1]
    else:
        step = np.asarray(targets, dtype=float) - p
    heading = np.array(start, dtype=float)
    out = np.empty(p.shape[:2])
    for k in range(p.shape[0]):
        d = step[k]
        moved = np.hypot(d[:, 0], d[:, 1]) > STILL_M
        heading = np.where(moved, np.arctan2(d[:, 1], d[:, 0]), heading)
        out[k] = heading
    return out


def frame_rows(t: np.ndarray, fps: float) -> np.ndarray:
    """The recorded row shown at each video frame, real time at ``fps``.

    Frame j shows the last row with ``t[k] <= t[0] + j / fps``; frames run from ``t[0]`` to
    ``t[-1]``, so a run of span T gives ``floor(T · fps) + 1`` frames.

    Examples
    --------
    >>> frame_rows(np.arange(10) * 0.01, 50).tolist()  # 100 Hz steps, 50 fps: every other
    [0, 2, 4, 6, 8]
    """
    t = np.asarray(t, dtype=float)
    span = float(t[-1] - t[0])
    n = int(np.floor(span * fps + 1e-9)) + 1
    times = t[0] + np.arange(n) / fps
    # A tolerance of 1e-9 s keeps a frame on the row recorded at its instant despite rounding.
    return np.clip(np.searchsorted(t, times + 1e-9, side="right") - 1, 0, t.size - 1)


def _bad(run_dir: Path, problem: str) -> ValueError:
    return ValueError(f"RUN_DIR {run_dir}: {problem}")


def load_replay(run_dir: str | Path) -> Replay:
    """Read a run directory's trajectory.

    Raises
    ------
    ValueError
        Not a directory, no or unreadable ``scenario.toml`` / ``timeseries.npz``, missing
        arrays, shapes that disagree with the scenario, no recorded step (one line naming the
        run directory).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise _bad(run_dir, "is not a directory")
    toml, npz = run_dir / "scenario.toml", run_dir / "timeseries.npz"
    for f in (toml, npz):
        if not f.is_file():
            raise _bad(run_dir, f"is not a run directory (no {f.name})")
    try:
        scenario = load_scenario(toml)
    except ScenarioError as e:
        raise _bad(run_dir, f"scenario.toml: {e}") from None
    try:
        with np.load(npz) as z:
            names = set(z.files)
            for need in ("t", "positions"):
                if need not in names:
                    raise _bad(run_dir, f"timeseries.npz has no array {need!r}")
            arrays = {k: z[k] for k in _ARRAYS if k in names}
    except (OSError, EOFError, zipfile.BadZipFile) as e:
        raise _bad(run_dir, f"timeseries.npz is unreadable ({type(e).__name__}: {e})") from None
    return _replay(run_dir, scenario, arrays)


def _replay(run_dir: Path, scenario: Scenario, arrays: dict[str, np.ndarray]) -> Replay:
    n = scenario.robots.count
    t = np.asarray(arrays["t"], dtype=float)
    positions = np.asarray(arrays["positions"], dtype=float)
    if t.ndim != 1 or positions.ndim != 3 or positions.shape[1:] != (n, 2):
        raise _bad(
            run_dir,
            f"timeseries.npz: t {t.shape} and positions {positions.shape} do not match "
            f"(S,) and (S, {n}, 2) for robots.count={n}",
        )
    per_step = {
        k: v for k, v in arrays.items() if k not in ("t", "coverage", "min_point_separation")
        and v.ndim >= 2
    }  # fmt: skip
    for k, v in per_step.items():
        if v.shape[1] != n:
            raise _bad(run_dir, f"timeseries.npz: {k} {v.shape} has not {n} robots per row")
    # An interrupted run may hold a few rows more in one array than in another: keep the rows
    # every array has.
    rows = [v.shape[0] for k, v in arrays.items() if k in ("coverage", "min_point_separation")]
    s = min([t.shape[0]] + [v.shape[0] for v in per_step.values()] + rows)
    if s == 0:
        raise _bad(run_dir, "timeseries.npz has no recorded step")
    if not (np.all(np.isfinite(t[:s])) and np.all(np.diff(t[:s]) > 0)):
        raise _bad(run_dir, "timeseries.npz: t is not finite and increasing")
    t, positions = t[:s], positions[:s]
    if not np.all(np.isfinite(positions)):
        raise _bad(run_dir, "timeseries.npz: positions are not finite")
    moving = arrays["moving"][:s].astype(bool) if "moving" in arrays else None
    if "headings" in arrays:
        headings = np.asarray(arrays["headings"][:s], dtype=float)
        d = scenario.robot.lookahead_m
        centres = positions - d * np.stack([np.cos(headings), np.sin(headings)], axis=-1)
        world = "mujoco"
    else:
        targets = arrays["targets"][:s] if "targets" in arrays else None
        headings = kinematic_headings(positions, targets, scenario.initial_headings())
        centres = positions
        world = "kinematic"
    ratio = None
    if "coverage" in arrays and "phi_mass" in arrays and float(arrays["phi_mass"]) > 0:
        ratio = np.asarray(arrays["coverage"][:s], dtype=float) / float(arrays["phi_mass"])
    if "min_point_separation" in arrays:
        separation = np.asarray(arrays["min_point_separation"][:s], dtype=float)
    else:
        separation = closest_pairs(positions)
    violation = None
    if "constraint" in arrays:
        violation = np.maximum(0.0, -np.asarray(arrays["constraint"][:s], dtype=float)).max(axis=1)
    return Replay(
        run_dir=run_dir,
        scenario=scenario,
        world=world,
        t=t,
        positions=positions,
        headings=headings,
        centres=centres,
        moving=moving,
        coverage_ratio=ratio,
        separation=separation,
        violation=violation,
    )


def closest_pairs(positions: np.ndarray) -> np.ndarray:
    """(S,) distance of the closest pair of each (N, 2) row of ``positions``, m (inf for
    N < 2)."""
    from scipy.spatial import cKDTree

    if positions.shape[1] < 2:
        return np.full(positions.shape[0], np.inf)
    return np.array([cKDTree(x).query(x, k=2)[0][:, 1].min() for x in positions])
