"""Mutation testing of the modules the verdicts rest on, with mutmut.

Run ``python benchmarks/mutation.py --module channel`` (one module; ``--module`` may repeat;
without it every module of `MODULES`, smallest first). Each module is mutated in a fresh copy
of the repository's tracked files under ``--work`` (the working tree is never touched), and
mutmut runs, for each mutant, the tests of that module's targeted selection that cover the
mutated function, in one process (``--max-children``, default 1). Writes
``benchmarks/results/mutation.json``: per module the mutants, killed, survived (including
"no tests": no selected test reaches the mutant), timeouts, and the names of the survivors
(``mutmut show NAME`` inside the module's work folder prints the diff).

Not part of CI: the eleven smaller modules take about a quarter of an hour on two cores, the
largest (geometry, routing, motion, network) much longer. docs/testing.md holds the latest result
and the reason each surviving mutant is equivalent, or the test that now kills it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_MUJOCO_RUN = "tests/covcomm/test_summary.py::test_paper_fast_in_mujoco_names_its_broken_separation"

#: Module name → (source file, the tests that target it). The selections are the test files
#: that mirror the module plus the direct tests of the properties the verdict rests on; none
#: runs a MuJoCo world, so every mutant is tried in seconds.
MODULES: dict[str, tuple[str, list[str]]] = {
    "channel": ("covcomm/channel.py", ["tests/covcomm/test_channel.py"]),
    "margins": (
        "covcomm/loop/margins.py",
        ["tests/loop/test_margins.py", "tests/loop/test_controller.py"],
    ),
    "stop": ("covcomm/loop/stop.py", ["tests/loop/test_stop.py"]),
    "wheels": ("controllers/wheels.py", ["tests/controllers/test_wheels.py"]),
    "lookahead": ("controllers/lookahead.py", ["tests/controllers/test_lookahead.py"]),
    "tracking": ("controllers/tracking.py", ["tests/controllers/test_tracking.py"]),
    "stats": ("covcomm/sinks/stats.py", ["tests/sinks/test_stats.py"]),
    "coverage": ("covcomm/coverage.py", ["tests/covcomm/test_coverage.py"]),
    "summary": (
        "covcomm/summary.py",
        ["tests/covcomm/test_summary.py", "tests/sinks/test_stats.py", f"--deselect={_MUJOCO_RUN}"],
    ),
    "aggregate": ("covcomm/sweep/aggregate.py", ["tests/sweep/test_sweep_aggregate.py"]),
    "network": (
        "covcomm/network.py",
        ["tests/covcomm/test_network.py", "tests/loop/test_controller.py"],
    ),
    "monitors": ("covcomm/sim/monitors.py", ["tests/sim/test_monitors.py"]),
    "geometry": ("covcomm/geometry.py", ["tests/covcomm/test_geometry.py"]),
    "routing": ("covcomm/routing.py", ["tests/covcomm/test_routing.py"]),
    "motion": (
        "covcomm/motion.py",
        ["tests/covcomm/test_motion.py", "tests/covcomm/test_motion_solver.py"],
    ),
}

#: mutmut's exit-code classes (mutmut 3.x `status_by_exit_code`).
KILLED = {"killed", "timeout", "segfault"}
SURVIVED = {"survived", "no tests"}


def tracked_files() -> list[str]:
    out = subprocess.run(
        [
            "git",
            "ls-files",
            "--cached",
            "--others",
            "--exclude-standard",
            "covcomm",
            "controllers",
            "models",
            "tests",
            "pyproject.toml",
        ],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    )
    return out.stdout.split()


def prepare(work: Path, source: str, tests: list[str]) -> None:
    """A copy of the tracked files in ``work`` with a [tool.mutmut] table for one module."""
    if work.exists():
        shutil.rmtree(work)
    for name in tracked_files():
        dst = work / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, dst)
    table = {
        "source_paths": ["covcomm", "controllers"],
        "only_mutate": [source],
        "also_copy": ["models"],
        "pytest_add_cli_args": ["-p", "no:cacheprovider", "-q", "--no-header"],
        "pytest_add_cli_args_test_selection": tests,
        # Each mutant in a fresh child of a server that only collected the tests: with the
        # default "fork" the children inherit the module caches (cached geometry tables,
        # trust polygons) filled by the clean run, so no mutant of their builders is ever run.
        "process_isolation": "forkserver",
    }
    lines = ["", "[tool.mutmut]"] + [f"{k} = {json.dumps(v)}" for k, v in table.items()]
    with open(work / "pyproject.toml", "a", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")


def statuses(work: Path, source: str) -> dict[str, str]:
    """Mutant name → mutmut status, from the meta file mutmut writes."""
    from mutmut.stats import status_by_exit_code

    meta = json.loads((work / "mutants" / (source + ".meta")).read_text())
    return {k: status_by_exit_code[v] for k, v in meta["exit_code_by_key"].items()}


def run_module(name: str, work_root: Path, max_children: int) -> dict[str, object]:
    source, tests = MODULES[name]
    work = work_root / name
    prepare(work, source, tests)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    cmd = [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=work, env=env, check=False, capture_output=True, text=True)
    wall_s = time.perf_counter() - t0
    (work / "mutmut.log").write_text(proc.stdout + proc.stderr)
    status = statuses(work, source)
    counts: dict[str, int] = {}
    for s in status.values():
        counts[s] = counts.get(s, 0) + 1
    return {
        "source": source,
        "tests": tests,
        "mutants": len(status),
        "killed": sum(counts.get(s, 0) for s in KILLED),
        "survived": sum(counts.get(s, 0) for s in SURVIVED),
        "not_checked": counts.get("not checked", 0),
        "counts": counts,
        "survivors": sorted(k for k, s in status.items() if s in SURVIVED),
        "wall_s": round(wall_s, 1),
        "work": str(work),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--module", action="append", choices=list(MODULES), help="repeatable")
    p.add_argument("--work", type=Path, default=Path("/tmp/covcomm-mutation"))
    p.add_argument("--max-children", type=int, default=1)
    p.add_argument("--out", type=Path, default=REPO / "benchmarks/results/mutation.json")
    args = p.parse_args(argv)
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    for name in args.module or list(MODULES):
        res = run_module(name, args.work, args.max_children)
        results[name] = res
        print(
            f"{name:10s} mutants {res['mutants']:4d}  killed {res['killed']:4d}  "
            f"survived {res['survived']:4d}  ({res['wall_s']} s)",
            flush=True,
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
