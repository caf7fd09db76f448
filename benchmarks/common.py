"""Shared helpers of the step benchmarks: recorded states, the scaled family, timing, output.

*Recorded states.* `record_states` runs a scenario's controller in the kinematic idealisation
(x_{k+1} = x_k + δ_k, what `covcomm.sim.kinematic.KinematicWorld` does) for a few seconds and
keeps the input of every control step — the measured positions and the agents' state — so a
benchmark can time `Network.step` on realistic inputs (multipliers converging, BFGS models
built up, robots moving and stopping) instead of on the start configuration only.

*Scaled family* (`scaled_scenario`): the paper scenario grown to N robots — arena side
2·sqrt(N/14) m, ceil(N/7) APs on a grid, the density stretched with the arena (means scaled by
side/2, covariances by side²/4, same weights; scale 1/|A| so that the mean density is the
paper's), the same channel l, u, and the robots started on 7-robot rings of radius 0.2 m around
the APs (the paper start, routing-feasible: every ring robot is within l of its AP).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
import types
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covcomm.loop import build_network
from covcomm.network import AgentState, Network
from covcomm.scenario import Scenario, from_dict, load_scenario

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"

__all__ = [
    "BASELINE",
    "RESULTS",
    "Recorded",
    "ap_grid",
    "baseline_modules",
    "median_time",
    "provenance",
    "record_states",
    "scaled_scenario",
    "time_phases",
    "use_modules",
    "write_json",
]


# ------------------------------------------------------------------ recorded control inputs


@dataclass(frozen=True)
class Recorded:
    """Inputs of consecutive control steps of one run (kinematic)."""

    scenario: Scenario
    network: Network
    positions: list[np.ndarray]
    states: list[AgentState]

    def __len__(self) -> int:
        return len(self.positions)

    def subsample(self, count: int) -> Iterable[tuple[np.ndarray, AgentState]]:
        """``count`` evenly spaced (positions, state) pairs over the run."""
        idx = np.unique(np.linspace(0, len(self) - 1, count).round().astype(int))
        return [(self.positions[k], self.states[k]) for k in idx]


def record_states(scenario: Scenario | str, duration_s: float, *, skip_s: float = 0.0) -> Recorded:
    """Run ``scenario`` kinematically for ``duration_s`` and keep each step's input.

    Steps before ``skip_s`` are run but not kept (the start is the least typical state).
    """
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    net = build_network(sc)
    x = sc.initial_positions()
    state = net.initial_state(len(x))
    dt = sc.motion.control_period_s
    positions, states = [], []
    for k in range(int(round(duration_s / dt))):
        if k * dt >= skip_s:
            positions.append(x.copy())
            states.append(state)
        out = net.step(x, state)
        state = out.state
        x = x + out.plan.steps
    return Recorded(scenario=sc, network=net, positions=positions, states=states)


# ------------------------------------------------------------------------- scaled family


def ap_grid(k: int, side: float) -> np.ndarray:
    """``k`` AP positions on a near-square grid filling [0, side]², (k, 2) m."""
    cols = int(np.ceil(np.sqrt(k)))
    rows = int(np.ceil(k / cols))
    gx = (np.arange(cols) + 0.5) * side / cols
    gy = (np.arange(rows) + 0.5) * side / rows
    return np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)[:k]


def scaled_scenario(
    n: int, *, base: str = "guarded-slow", paper_aps_for_14: bool = False
) -> Scenario:
    """The paper scenario ``base`` grown to ``n`` robots (module docstring)."""
    sc = load_scenario(base)
    data = sc.to_dict()
    side = 2.0 * np.sqrt(n / 14.0)
    k = int(np.ceil(n / 7))
    aps = ap_grid(k, side)
    if paper_aps_for_14 and n == 14:
        aps = np.array(sc.access_points.positions, dtype=float)
    s = side / 2.0
    data["name"] = f"{sc.name}-n{n}"
    data["arena"] = {"vertices": [[0, 0], [side, 0], [side, side], [0, side]]}
    dens = data["density"]
    dens["means"] = (np.array(dens["means"], dtype=float) * s).tolist()
    dens["covariances"] = (np.array(dens["covariances"], dtype=float) * s * s).tolist()
    dens["scale"] = 1.0 / (side * side)
    data["access_points"]["positions"] = aps.tolist()
    ring = 0.2 * np.column_stack(
        [np.cos(2 * np.pi * np.arange(7) / 7), np.sin(2 * np.pi * np.arange(7) / 7)]
    )
    x = (aps[:, None, :] + ring[None]).reshape(-1, 2)[:n]
    robots = data["robots"]
    robots["count"] = n
    robots.pop("ring_radius_m", None)
    robots["positions"] = x.tolist()
    d = x[:, None, :] - aps[None]
    away = d[np.arange(n), np.argmin(np.einsum("nki,nki->nk", d, d), axis=1)]
    robots["headings_rad"] = np.arctan2(away[:, 1], away[:, 0]).tolist()
    return from_dict(data)


# ---------------------------------------------------------------- the code before tuning

#: Revision whose geometry, coverage, channel and motion modules are the "before" of the
#: performance work (the last commit before it touched them).
BASELINE = "274fd53"


def source_at(rev: str, path: str) -> str:
    """The text of ``path`` (relative to the repository) as of git revision ``rev``."""
    return subprocess.run(
        ["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout


def baseline_modules(rev: str = BASELINE) -> dict[str, types.ModuleType]:
    """covcomm's geometry, coverage, channel and motion modules as of git revision ``rev``,
    loaded under private names next to the current package (for before/after timings in one
    process). Their ``from covcomm.x import`` lines bind the current versions of the other
    modules, whose interfaces these four did not change."""
    out: dict[str, types.ModuleType] = {}
    for name in ("geometry", "channel", "coverage", "motion"):
        text = source_at(rev, f"covcomm/{name}.py")
        mod = types.ModuleType(f"_baseline_{name}")
        mod.__file__ = f"<{rev}:covcomm/{name}.py>"
        sys.modules[mod.__name__] = mod  # dataclasses look their module up
        exec(compile(text, mod.__file__, "exec"), mod.__dict__)
        out[name] = mod
    # The routing layer checks for the current Links class; the old links() builds it.
    import covcomm.channel

    out["channel"].Links = covcomm.channel.Links
    return out


def use_modules(net: Network, mods: dict[str, types.ModuleType]) -> Callable[[], None]:
    """Make `Network.step` call ``mods``' functions; returns the function undoing it."""
    import covcomm.network as nw

    names = {
        "voronoi": "geometry",
        "safe_cells": "geometry",
        "evaluate": "coverage",
        "links": "channel",
        "plan_steps": "motion",
        "bfgs_update": "motion",
        "clamp_eigenvalues": "motion",
    }
    saved = {k: getattr(nw, k) for k in names}
    for k, mod in names.items():
        setattr(nw, k, getattr(mods[mod], k))

    def undo() -> None:
        for k, v in saved.items():
            setattr(nw, k, v)

    return undo


# ----------------------------------------------------------------------------- timing


def median_time(fn: Callable[[], Any], *, repeat: int, number: int = 1, warmup: int = 2) -> float:
    """Median over ``repeat`` samples of the mean wall time of ``number`` calls, s."""
    for _ in range(warmup):
        fn()
    clock = time.perf_counter
    samples = np.empty(repeat)
    for r in range(repeat):
        t0 = clock()
        for _ in range(number):
            fn()
        samples[r] = (clock() - t0) / number
    return float(np.median(samples))


def time_phases(
    net: Network, inputs: Iterable[tuple[np.ndarray, AgentState]], *, rounds: int
) -> dict[str, float]:
    """Medians over all (input, round) samples of `Network.step` and its phases, s.

    Each round calls ``step`` once on every input (so every sample is a different, realistic
    state); keys ``geometry``, ``coverage``, ``routing``, ``motion``, ``total``.
    """
    inputs = list(inputs)
    clock = time.perf_counter
    samples: dict[str, list[float]] = {}
    for pos, st in inputs[:3]:  # warm caches (solvers, imports)
        net.step(pos, st)
    for _ in range(rounds):
        for pos, st in inputs:
            ph: dict[str, float] = {}
            t0 = clock()
            net.step(pos, st, timings=ph)
            ph["total"] = clock() - t0
            for key, v in ph.items():
                samples.setdefault(key, []).append(v)
    return {key: float(np.median(v)) for key, v in samples.items()}


# ----------------------------------------------------------------------------- output


_PACKAGES = ("covcomm", "numpy", "scipy", "piqp", "cvxpy", "clarabel", "osqp")


def provenance(packages: tuple[str, ...] = _PACKAGES) -> dict[str, Any]:
    """Versions of ``packages``, git revision and uncommitted files, machine and load."""
    import importlib.metadata as md

    versions = {}
    for pkg in packages:
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None

    def git(*args: str) -> str | None:
        try:
            return subprocess.run(
                ["git", *args], cwd=ROOT, capture_output=True, text=True, check=False
            ).stdout.strip()
        except OSError:
            return None

    dirty = git("status", "--porcelain", "--", "covcomm", "controllers")
    return {
        "versions": versions,
        "git_revision": git("rev-parse", "HEAD") or None,
        "dirty_files": None if dirty is None else dirty.splitlines(),
        "covcomm_dirty": None if dirty is None else bool(dirty),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "argv": sys.argv,
    }


def results_path(name: str | Path) -> Path:
    """``benchmarks/results/<name>.json``, or ``name`` itself when it ends in ``.json`` (a
    benchmark's ``--out FILE.json``)."""
    if str(name).endswith(".json"):
        return Path(name)
    return RESULTS / f"{name}.json"


def write_json(name: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus provenance) to :func:`results_path` of ``name``."""
    path = results_path(name)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {**payload, "provenance": provenance()}
    path.write_text(json.dumps(payload, indent=2) + "\n")
    return path
