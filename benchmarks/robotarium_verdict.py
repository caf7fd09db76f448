"""The verdict of the Robotarium-sized built-ins: paper-slow, guarded-slow and robust-slow
exported to the Robotarium (``covcomm export robotarium``), each seed's mapped scenario run in
the kinematic world, the Robotarium's model (``--world robotarium``) and MuJoCo, and its
submission run in the Robotarium's own simulator (the PyPI release, headless).

robust-slow runs in the Robotarium's model twice: with the testbed's robust controller (κ = 0
there: the model sets speeds at once) and with the submission's, κ calibrated on that model at
export time (``controller = covcomm.export.robotarium_robust:SubmissionRobustController``).

Seeds differ by a start jitter (``robots.start_jitter_m``, 6 mm by default: the source rings
leave 13.6 mm over 2ρ). Per run: the five
guarantees of ``summary.json``'s verdict, H/∫φ, the violation after the transient, and the
Robotarium's rules — collision errors (centres 0.025 m ahead within 0.135 m) and boundary
errors at every 0.033 s step, from the chassis poses of the rigid-body worlds; the PyPI
simulator's own count (its rule: centres within 0.11 m) for the submission.

    python benchmarks/robotarium_verdict.py --seeds 5 --write-doc

``--scenarios robust-slow --previous benchmarks/results/robotarium_verdict.json`` re-measures
one built-in and keeps the others' entries of an earlier result (same seeds and jitter).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from covcomm.scenario import apply_overrides, load_scenario

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from ensembles import cpu_model, replace_region  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
DOC = ROOT / "docs" / "robotarium.md"
SCENARIOS = ("paper-slow", "guarded-slow", "robust-slow")
WORLDS = ("kinematic", "robotarium", "mujoco")
#: The robust submission's own controller in the Robotarium's model (κ of the export).
SUBMISSION_WORLD = "robotarium-submission"
SUBMISSION_CONTROLLER = "covcomm.export.robotarium_robust:SubmissionRobustController"
KEYS = (
    "bodies_never_touch",
    "points_2rho_apart",
    "speed_within_alpha",
    "violation_bounded",
    "coverage_converged",
)


def rules_from_timeseries(run: Path, arena: np.ndarray) -> dict[str, int] | None:
    """V2's collision and boundary errors at every logged step (the 0.033 s steps)."""
    from covcomm.sim.robotarium_model import V2, RuleCounts

    ts = np.load(run / "timeseries.npz")
    if "headings" not in ts.files:
        return None
    x0, y0 = arena.min(axis=0)
    x1, y1 = arena.max(axis=0)
    rules = RuleCounts()
    for c, h in zip(ts["body_positions"], ts["headings"], strict=True):
        poses = np.column_stack([c, h])
        dist = np.minimum.reduce([c[:, 0] - x0, x1 - c[:, 0], c[:, 1] - y0, y1 - c[:, 1]])
        rules.validate(V2, poses, np.zeros((c.shape[0], 2)), boundary_distance_m=dist)
    return {"collision_errors": rules.collision, "boundary_errors": rules.boundary}


def run_world(scenario_file: Path, world: str, out: Path, duration: float | None) -> dict:
    from covcomm.run import run_scenario

    sc = load_scenario(str(scenario_file))
    if duration is not None:
        sc = apply_overrides(sc, [f"run.duration_s={duration}"])
    if world == SUBMISSION_WORLD:
        sc, world = apply_overrides(sc, [f"controller={SUBMISSION_CONTROLLER}"]), "robotarium"
    res = run_scenario(sc, world=world, out_dir=out, figures=False, progress=False)
    s = res.summary
    entry: dict[str, Any] = {k: bool(s["verdict"][k]["holds"]) for k in KEYS}
    entry["final_ratio"] = s["coverage"]["final_ratio"]
    entry["violation"] = s["communication"]["max_violation_after_transient"]
    entry["sim_time_s"] = s["sim_time_s"]
    entry["separation_over_2rho"] = s["safety"]["min_point_separation_m"] / s["safety"]["two_rho_m"]
    entry["speed_over_alpha"] = s["speed"]["max_point_speed_mps"] / s["speed"]["alpha_mps"]
    entry["rules"] = rules_from_timeseries(out, np.array(sc.arena.vertices))
    return entry


def run_pypi(folder: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(MPLBACKEND="Agg", ROBOTARIUM_SHOW_FIGURE="0")
    proc = subprocess.run(
        [sys.executable, "main.py"], cwd=folder, env=env, capture_output=True, text=True,
        check=False,
    )  # fmt: skip
    text = proc.stdout
    found = {k: re.search(rf"Simulation had (\d+) iteration\(s\)[^\n]*{w}", text)
             for k, w in (("boundary", "boundaries"), ("collision", "collided"))}  # fmt: skip
    return {
        "exit": proc.returncode,
        "no_errors": "No errors in your simulation!" in text,
        "collision_errors": int(found["collision"].group(1)) if found["collision"] else 0,
        "boundary_errors": int(found["boundary"].group(1)) if found["boundary"] else 0,
    }


def table(results: dict[str, Any]) -> str:
    lines = [
        "| scenario | world | runs | " + " | ".join(k.replace("_", " ") for k in KEYS)
        + " | H/∫φ (median) | min separation / 2ρ | max point speed / α "
        "| Robotarium errors (collision / boundary) |",
        "|---|---|---|" + "---|" * len(KEYS) + "---|---|---|---|",
    ]  # fmt: skip
    for name in SCENARIOS:
        for world in (*WORLDS[:2], SUBMISSION_WORLD, *WORLDS[2:], "pypi"):
            runs = results.get(name, {}).get(world, [])
            if not runs:
                continue
            n = len(runs)
            if world == "pypi":
                cols = ["—"] * len(KEYS) + ["—", "—", "—"]
                c = sum(r["collision_errors"] for r in runs)
                b = sum(r["boundary_errors"] for r in runs)
                ok = sum(r["no_errors"] for r in runs)
                err = f"{c} / {b} ({ok}/{n} 'No errors')"
                label = "Robotarium simulator (PyPI), the submission"
            else:
                cols = [f"{sum(r[k] for r in runs)}/{n}" for k in KEYS]
                cols.append(f"{np.median([r['final_ratio'] for r in runs]):.4f}")
                cols.append(f"{min(r['separation_over_2rho'] for r in runs):.6f}")
                cols.append(f"{max(r['speed_over_alpha'] for r in runs):.4f}")
                rules = [r["rules"] for r in runs if r["rules"] is not None]
                err = (
                    f"{sum(r['collision_errors'] for r in rules)} / "
                    f"{sum(r['boundary_errors'] for r in rules)}"
                    if rules
                    else "— (no headings)"
                )
                label = {
                    "robotarium": "robotarium (κ = 0)" if name.startswith("robust") else world,
                    SUBMISSION_WORLD: "robotarium, the submission's κ",
                }.get(world, world)
            lines.append(f"| {name} | {label} | {n} | " + " | ".join(cols) + f" | {err} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jitter-m", type=float, default=0.006)
    ap.add_argument("--duration", type=float, default=None, help="else the scenario's")
    ap.add_argument("--worlds", default=",".join((*WORLDS, "pypi")))
    ap.add_argument("--out", type=Path, default=RESULTS / "robotarium_verdict.json")
    ap.add_argument("--quick", action="store_true", help="1 seed of 0.33 s, kinematic + pypi")
    ap.add_argument("--write-doc", action="store_true", help="update docs/robotarium.md")
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    ap.add_argument("--previous", type=Path, help="an earlier result for the other scenarios")
    args = ap.parse_args()
    previous: dict[str, Any] = {}
    others = [name for name in SCENARIOS if name not in args.scenarios]
    if others:
        if args.previous is None:
            sys.exit(
                f"--scenarios {' '.join(args.scenarios)}: --previous FILE is needed for {others}"
            )
        old = json.loads(args.previous.read_text())
        if old.get("seeds") != args.seeds or old.get("jitter_m") != args.jitter_m:
            sys.exit(
                f"--previous {args.previous}: seeds={old.get('seeds')}, "
                f"jitter_m={old.get('jitter_m')}, not --seeds {args.seeds} --jitter-m "
                f"{args.jitter_m}"
            )
        previous = {name: old["results"][name] for name in others}
    from covcomm.cli import main as covcomm

    seeds = 1 if args.quick else args.seeds
    duration = 0.33 if args.quick else args.duration
    worlds = ("kinematic", "pypi") if args.quick else tuple(args.worlds.split(","))
    results: dict[str, Any] = {name: previous.get(name, {}) for name in SCENARIOS}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios:
            for seed in range(seeds):
                sub = Path(tmp) / f"{name}-{seed}"
                sets = [f"seed={seed}", f"robots.start_jitter_m={args.jitter_m}"]
                if duration is not None:
                    sets.append(f"run.duration_s={duration}")
                argv = ["export", "robotarium", name, "--out", str(sub)]
                if covcomm([*argv, *[a for s in sets for a in ("--set", s)]]) != 0:
                    raise SystemExit(f"export of {name} seed {seed} failed")
                params = json.loads((sub / "submission.json").read_text())
                if "robust" in params:
                    results[name].setdefault("kappa", []).append(params["robust"]["kappa"])
                todo = list(worlds)
                if name.startswith("robust") and "robotarium" in todo:
                    todo.insert(todo.index("robotarium") + 1, SUBMISSION_WORLD)
                for world in todo:
                    print(f"{name} seed {seed} {world}", flush=True)
                    if world == "pypi":
                        entry = run_pypi(sub)
                    else:
                        out = Path(tmp) / f"run-{name}-{seed}-{world}"
                        entry = run_world(sub / "scenario.toml", world, out, None)
                    entry["seed"] = seed
                    results[name].setdefault(world, []).append(entry)
    body = table(results)
    print(body)
    cmd = "python benchmarks/robotarium_verdict.py " + " ".join(sys.argv[1:])
    data = {"command": cmd.strip(), "cpu": cpu_model(), "python": sys.version.split()[0],
            "seeds": seeds, "jitter_m": args.jitter_m, "results": results}  # fmt: skip
    if args.quick:  # a smoke run: the measured results stay as they are
        return
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=1) + "\n")
    if args.write_doc:
        note = f"{seeds} seeds each (start jitter {args.jitter_m * 1e3:g} mm), {data['cpu']}."
        for name in SCENARIOS:
            kappas = results[name].get("kappa")
            if kappas:
                lo, hi = min(kappas), max(kappas)
                span = f"{lo:.4g}" if f"{lo:.4g}" == f"{hi:.4g}" else f"{lo:.4g}–{hi:.4g}"
                note += (
                    f" {name}'s submissions: κ = {span}, calibrated on the Robotarium's model "
                    "at export."
                )
        replace_region(DOC, "robotarium-verdict", body + "\n\n" + note)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
