"""This revision against another, interleaved in one process: `Network.step` and whole runs.

Run ``python benchmarks/bench_revisions.py REV`` (``--quick`` for a smoke run; REV ``.``
compares this tree with a copy of itself: the method's noise floor). Writes
``benchmarks/results/revisions_<REV>.json`` (``--out FILE.json`` elsewhere).

Two processes started one after the other on a shared machine measure the machine as much as
the code: on 2 shared cores the same ``bench_step.py`` gave medians up to 25 % apart from one
process to the next, by the same fraction in every phase. Here REV's ``covcomm`` is exported
(``git archive``) and imported beside this tree's as packages of their own (``covcomm_rev``,
``controllers_rev``: the export with its imports renamed), so both run in one process on the
same inputs and the machine's drift falls on both alike.

- **step**: for each scenario (default ``guarded-slow`` and ``paper-slow``, N = 14), the
  states of a 3 s kinematic run from the paper start, recorded with this tree's
  `Network.step` while REV's steps alongside; both must give the same motion plan bit for bit
  at every step (else the comparison is of different work, and the benchmark stops). Then 100
  evenly spaced states, each timed with both revisions back to back in alternating order, for
  ``--rounds`` rounds; per phase the ratio of the medians and the median of the pairwise
  ratios (this revision / REV).
- **run** (``--runs K``, MuJoCo): whole ``run_scenario`` calls of each scenario (trace and
  figures off, 2 s simulated), alternating between the revisions K times after one untimed
  run of each; the loop's wall time per control step (``wall_time_s / steps`` of each
  summary: what happens in the loop once per run included) and the mean step
  (``timing_ms_mean_per_step.total``: the steps alone), and their ratios. A run lasts
  seconds, over which this machine's speed drifts by tens of percent: compare with REV ``.``
  before reading a few percent into them. (Closed loops stepped in turns, in two threads, were
  tried and dropped: the same tree against its copy came out up to 1.45 × apart.)
"""

from __future__ import annotations

import argparse
import importlib
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import write_json  # noqa: E402
from ensembles import cpu_model  # noqa: E402

from covcomm.loop import build_network  # noqa: E402
from covcomm.run import run_scenario  # noqa: E402
from covcomm.scenario import apply_overrides, load_scenario  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PHASES = ("geometry", "coverage", "routing", "motion", "total")
#: The revision's packages and how they are renamed, with the data they find beside them.
PACKAGES = {"covcomm": "covcomm_rev", "controllers": "controllers_rev"}
DATA = ("models",)
#: Imports of a package, renamed in the export: ``pkg.x``, ``from pkg import``, ``import pkg``.
_IMPORTS = {
    old: re.compile(rf"\b{old}(?=\.[A-Za-z_]|\s+import\b|\s*$)", re.MULTILINE) for old in PACKAGES
}


def export_revision(rev: str, root: Path) -> Any:
    """REV's packages under ``root`` as ``covcomm_rev`` and ``controllers_rev`` (its
    ``models/`` beside them, where its worlds look); returns ``covcomm_rev``."""
    if rev == ".":  # this tree as it is on disk: the method's noise floor (an A/A run)
        for name in (*PACKAGES, *DATA):
            shutil.copytree(REPO / name, root / name, ignore=shutil.ignore_patterns("__pycache__"))
    else:
        tar = subprocess.run(
            ["git", "-C", str(REPO), "archive", rev, *PACKAGES, *DATA],
            capture_output=True, check=True,
        ).stdout  # fmt: skip
        subprocess.run(["tar", "-x", "-C", str(root)], input=tar, check=True)
    for old, new in PACKAGES.items():
        (root / old).rename(root / new)
    for new in PACKAGES.values():
        for path in (root / new).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            for old, pattern in _IMPORTS.items():
                text = pattern.sub(PACKAGES[old], text)
            path.write_text(text, encoding="utf-8")
    sys.path.insert(0, str(root))
    return importlib.import_module("covcomm_rev")


def _rev_build_network(rev_pkg: Any) -> Any:
    """REV's `build_network` (in ``covcomm.loop`` since the loop became a library, in
    ``covcomm.run`` before)."""
    for where in ("loop", "run"):
        try:
            return importlib.import_module(f"covcomm_rev.{where}").build_network
        except (ImportError, AttributeError):
            continue
    raise RuntimeError("the revision has no build_network in covcomm.loop or covcomm.run")


def record_both(name: str, rev_pkg: Any, duration_s: float) -> dict[str, Any]:
    """The inputs of every step of a kinematic run, with both revisions' agent states."""
    rev_scenario = importlib.import_module("covcomm_rev.scenario").load_scenario(name)
    sc = load_scenario(name)
    net, rev_net = build_network(sc), _rev_build_network(rev_pkg)(rev_scenario)
    x = sc.initial_positions()
    if not np.array_equal(x, rev_scenario.initial_positions()):
        raise RuntimeError(f"{name}: the revisions start from different positions")
    state, rev_state = net.initial_state(len(x)), rev_net.initial_state(len(x))
    steps = int(round(duration_s / sc.motion.control_period_s))
    positions, states, rev_states = [], [], []
    for k in range(steps):
        positions.append(x.copy())
        states.append(state)
        rev_states.append(rev_state)
        out, rev_out = net.step(x, state), rev_net.step(x, rev_state)
        if not np.array_equal(out.plan.steps, rev_out.plan.steps):
            raise RuntimeError(f"{name}: the revisions' motion plans differ at step {k}")
        state, rev_state = out.state, rev_out.state
        x = x + out.plan.steps
    return {
        "nets": (net, rev_net),
        "positions": positions,
        "states": (states, rev_states),
    }


def time_steps(rec: dict[str, Any], n_states: int, rounds: int) -> dict[str, dict[str, float]]:
    """Interleaved timings of both revisions' `Network.step` on the same states."""
    idx = np.unique(np.linspace(0, len(rec["positions"]) - 1, n_states).round().astype(int))
    times: dict[str, dict[str, list[float]]] = {"this": {}, "rev": {}}
    clock = time.perf_counter
    for r in range(rounds):
        for i in idx:
            order = [("this", 0), ("rev", 1)]
            if (r + int(i)) % 2:
                order.reverse()
            for label, side in order:
                net, state = rec["nets"][side], rec["states"][side][i]
                tm: dict[str, float] = {}
                t = clock()
                net.step(rec["positions"][i], state, timings=tm)
                tm["total"] = clock() - t
                for phase in PHASES:
                    times[label].setdefault(phase, []).append(tm[phase])
    out: dict[str, dict[str, float]] = {}
    for phase in PHASES:
        this, rev = np.array(times["this"][phase]), np.array(times["rev"][phase])
        out[phase] = {
            "rev_ms": 1e3 * float(np.median(rev)),
            "this_ms": 1e3 * float(np.median(this)),
            "ratio_of_medians": float(np.median(this) / np.median(rev)),
            "median_pairwise_ratio": float(np.median(this / rev)),
            "pairwise_ratio_p10_p90": [float(v) for v in np.percentile(this / rev, [10, 90])],
        }
    return out


def time_runs(name: str, rev_pkg: Any, runs: int, duration_s: float) -> dict[str, Any]:
    """Alternating whole MuJoCo runs of both revisions: wall time of the loop per step."""
    rev_scenario_mod = importlib.import_module("covcomm_rev.scenario")
    rev_run = importlib.import_module("covcomm_rev.run").run_scenario
    overrides = ["trace.enabled=false"]
    sc = apply_overrides(load_scenario(name), overrides)
    rev_sc = rev_scenario_mod.apply_overrides(rev_scenario_mod.load_scenario(name), overrides)
    per_step: dict[str, list[float]] = {"this": [], "rev": []}
    step_mean: dict[str, list[float]] = {"this": [], "rev": []}
    with tempfile.TemporaryDirectory(prefix="bench_revisions_") as tmp:
        for k in range(-1, runs):  # k = -1: one untimed run each (imports, first compiles)
            order = [("this", run_scenario, sc), ("rev", rev_run, rev_sc)]
            if k % 2:
                order.reverse()
            for label, fn, scenario in order:
                res = fn(
                    scenario,
                    world="mujoco",
                    out_dir=Path(tmp) / f"{label}{k + 1}",
                    duration_s=duration_s,
                    figures=False,
                )
                s = res.summary
                if k >= 0:
                    per_step[label].append(1e3 * s["wall_time_s"] / s["steps"])
                    step_mean[label].append(s["timing_ms_mean_per_step"]["total"])
    out: dict[str, Any] = {"runs": runs, "duration_s": duration_s}
    for key, values in (("wall", per_step), ("step", step_mean)):
        this, rev = np.array(values["this"]), np.array(values["rev"])
        out[key] = {
            "rev_ms_per_step": rev.tolist(),
            "this_ms_per_step": this.tolist(),
            "ratio_of_medians": float(np.median(this) / np.median(rev)),
            "median_pairwise_ratio": float(np.median(this / rev)),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the revision to compare against (git), or . for this tree")
    ap.add_argument("--scenarios", nargs="+", default=["guarded-slow", "paper-slow"])
    ap.add_argument("--rounds", type=int, default=5, help="step: rounds over the states")
    ap.add_argument("--runs", type=int, default=0, help="MuJoCo runs per revision (default 0)")
    ap.add_argument("--run-duration", type=float, default=2.0, help="simulated s per run")
    ap.add_argument("--quick", action="store_true", help="few states, one round, 1 s recorded")
    ap.add_argument("--out", help="results name or FILE.json (default revisions_<REV>)")
    args = ap.parse_args()
    if args.rev == ".":
        rev = "this-tree"
    else:
        found = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "--verify", f"{args.rev}^{{commit}}"],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        if found.returncode != 0:
            ap.error(f"rev: {args.rev!r} is not a revision of {REPO} ({found.stderr.strip()})")
        rev = found.stdout.strip()
    duration, n_states, rounds = (1.0, 20, 1) if args.quick else (3.0, 100, args.rounds)
    if args.quick:
        args.runs, args.run_duration = min(args.runs, 1), min(args.run_duration, 0.5)
    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    result: dict[str, Any] = {
        "rev": rev,
        "cpu_model": cpu_model(),
        "load_at_start": load,
        "rounds": rounds,
        "step": {},
        "run": {},
    }
    with tempfile.TemporaryDirectory(prefix="covcomm_rev_") as root:
        rev_pkg = export_revision(args.rev if args.rev == "." else rev, Path(root))
        for name in args.scenarios:
            rec = record_both(name, rev_pkg, duration)
            result["step"][name] = time_steps(rec, n_states, rounds)
            for phase, r in result["step"][name].items():
                print(
                    f"{name:14s} {phase:9s} {rev} {r['rev_ms']:7.3f} ms"
                    f"  this {r['this_ms']:7.3f} ms"
                    f"  ratio of medians {r['ratio_of_medians']:.3f}"
                    f"  median pairwise {r['median_pairwise_ratio']:.3f}"
                )
            if args.runs:
                r = time_runs(name, rev_pkg, args.runs, args.run_duration)
                result["run"][name] = r
                for key, what in (("wall", "loop wall / steps"), ("step", "mean step")):
                    v = r[key]
                    print(
                        f"{name:14s} MuJoCo {what:17s} {rev} "
                        f"{np.median(v['rev_ms_per_step']):.3f} ms  this "
                        f"{np.median(v['this_ms_per_step']):.3f} ms  ratio of medians "
                        f"{v['ratio_of_medians']:.3f}  median pairwise "
                        f"{v['median_pairwise_ratio']:.3f}"
                    )
    result["load_at_end"] = Path("/proc/loadavg").read_text().split()[0] if load != "?" else "?"
    path = write_json(args.out or f"revisions_{rev}", result)
    print(f"CPU {result['cpu_model']}, load {load} → {result['load_at_end']}; wrote {path}")


if __name__ == "__main__":
    main()
