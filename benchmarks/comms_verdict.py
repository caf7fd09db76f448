"""The communication verdict: what breaks first under lost or late messages and failures.

    python benchmarks/comms_verdict.py --run [--world kinematic|mujoco|both] [--workers 2]
                                       [--runs DIR] [--out FILE.json] [--quick]
    python benchmarks/comms_verdict.py            # only aggregate sweeps already run

Runs (with ``--run``) the sweeps ``benchmarks/sweeps/comms-{loss,fixed,delay,silent,outage}-
<world>.toml`` through ``covcomm sweep`` into ``DIR/sweep-comms-*-<world>/`` (``--runs``, default
``runs/``; re-running resumes)
and aggregates their run directories: guarded-slow, 25 s, packet traffic on, 5 seeds with a
1 mm start jitter, rows loss none / reliability / fixed 10 % / 30 %, delay 1 / 5 steps, robot 10
silent at 10 s, AP 0 out 5–15 s. Per row, median [min–max] over the seeds of: contact events,
min point separation / 2ρ, max violation after the start transient, delivered fraction
of the data packets, the longest queue, final H / ∫φ, and how many seeds converged (strict
criterion). Writes ``benchmarks/results/comms_verdict.json`` (or ``--out``: every run's numbers,
the CPU and the command) and prints the markdown tables of ``docs/communication.md`` (written
there with ``--write-doc``).
``--quick`` (the docs' smoke test): the loss sweep of the kinematic world only, one seed of
0.3 s, in a temporary directory.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ensembles import complete_runs as sweep_runs  # noqa: E402
from ensembles import cpu_model, replace_region, run_sweep, shortened_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "benchmarks" / "sweeps"
RESULTS = ROOT / "benchmarks" / "results"
DOC = ROOT / "docs" / "communication.md"
FILES = ("loss", "fixed", "delay", "silent", "outage")
ROWS = (
    "loss none",
    "loss reliability",
    "fixed loss 10 %",
    "fixed loss 30 %",
    "delay 1 step",
    "delay 5 steps",
    "robot 10 silent at 10 s",
    "AP 0 out 5–15 s",
)
#: (key, header, how to read it from a summary, format)
COLUMNS = (
    ("contacts", "contacts", lambda s: sum(s["safety"]["contacts"].values()), "d"),
    (
        "separation",
        "min separation / 2ρ",
        lambda s: s["safety"]["min_point_separation_m"] / s["safety"]["two_rho_m"],
        ".3f",
    ),
    (
        "violation",
        "violation after the transient",
        lambda s: s["communication"]["max_violation_after_transient"],
        ".2g",
    ),
    ("delivered", "delivered fraction", lambda s: s["traffic"]["delivered_fraction"], ".3f"),
    ("max_queue", "max queue", lambda s: s["traffic"]["max_queue"], "d"),
    ("final_ratio", "H final / ∫φ", lambda s: s["coverage"]["final_ratio"], ".4f"),
)
#: Context columns (a second table).
CONTEXT = (
    (
        "violation_time",
        "time violated (robot·steps)",
        lambda s: s["communication"]["violation_time_fraction"],
        ".3f",
    ),
    ("lost", "messages lost", lambda s: s["comms"]["lost_fraction"], ".3f"),
    ("delay", "mean packet delay, s", lambda s: s["traffic"]["mean_delay_s"], ".3f"),
    ("backlog", "max backlog, packets", lambda s: s["traffic"]["max_backlog"], "d"),
    ("wall", "wall time, s", lambda s: s["wall_time_s"], ".0f"),
)


def row_of(scenario: dict[str, Any]) -> str:
    """The verdict row a resolved scenario belongs to."""
    c, f = scenario["comms"], scenario["faults"]
    if f.get("robot_failures"):
        return "robot 10 silent at 10 s"
    if f.get("ap_outages"):
        return "AP 0 out 5–15 s"
    if c["delay_steps"]:
        return f"delay {c['delay_steps']} step" + ("s" if c["delay_steps"] > 1 else "")
    if c["loss"] == "fixed":
        return f"fixed loss {round(100 * c['loss_probability'])} %"
    return f"loss {c['loss']}"


def run_sweeps(world: str, workers: int, runs: Path, files: tuple[str, ...], quick: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for stem in files:
            path = SWEEPS / f"comms-{stem}-{world}.toml"
            if quick:
                path = shortened_sweep(path, Path(tmp), seeds=1, duration_s=0.3)
            run_sweep(path, runs / f"sweep-comms-{stem}-{world}", workers=workers)


def complete_runs(sweep_dir: Path) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """The complete runs under ``sweep_dir/runs``: each one's resolved scenario and its entry
    (id, seed, convergence and every column of :data:`COLUMNS` and :data:`CONTEXT`)."""
    out = []
    for name, s, sc in sweep_runs(sweep_dir):
        entry = {"id": name, "seed": sc["seed"], "converged": bool(s["converged"])}
        entry["convergence_time_s"] = s["convergence_time_s"]
        for key, _, read, _ in COLUMNS + CONTEXT:
            try:
                entry[key] = read(s)
            except (KeyError, TypeError, ZeroDivisionError):
                entry[key] = None
        out.append((sc, entry))
    return out


def collect(world: str, runs_dir: Path, files: tuple[str, ...] = FILES) -> dict[str, list]:
    """Every complete run of the world's sweeps, by row: its seed and numbers."""
    rows: dict[str, list[dict[str, Any]]] = {r: [] for r in ROWS}
    for stem in files:
        for sc, entry in complete_runs(runs_dir / f"sweep-comms-{stem}-{world}"):
            rows[row_of(sc)].append(entry)
    return rows


def _stat(values: list[Any], spec: str) -> str:
    v = [x for x in values if x is not None]
    if not v:
        return "—"
    med, lo, hi = (float(np.median(v)), float(min(v)), float(max(v)))
    if spec == "d":
        return f"{med:.0f} [{lo:.0f}–{hi:.0f}]"
    return f"{med:{spec}} [{lo:{spec}}–{hi:{spec}}]"


def table(rows: dict[str, list[dict[str, Any]]], columns: tuple, *, converged: bool) -> str:
    head = ["row", "runs", *(c[1] for c in columns)] + (["converged"] if converged else [])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in ROWS:
        runs = rows[name]
        if not runs:
            continue
        cells = [name, str(len(runs))]
        cells += [_stat([r[c[0]] for r in runs], c[3]) for c in columns]
        if converged:
            k = sum(r["converged"] for r in runs)
            times = [r["convergence_time_s"] for r in runs if r["converged"]]
            cells.append(f"{k}/{len(runs)}" + (f" ({np.median(times):.1f} s)" if times else ""))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", choices=("kinematic", "mujoco", "both"), default="both")
    ap.add_argument("--run", action="store_true", help="run (or resume) the sweeps first")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=Path, default=ROOT / "runs", help="where the sweeps go")
    ap.add_argument("--out", type=Path, default=RESULTS / "comms_verdict.json")
    ap.add_argument("--quick", action="store_true", help="kinematic loss sweep, 1 seed of 0.3 s")
    ap.add_argument("--write-doc", action="store_true", help="update docs/communication.md")
    args = ap.parse_args()
    worlds = (
        ("kinematic",)
        if args.quick
        else ("kinematic", "mujoco")
        if args.world == "both"
        else (args.world,)
    )
    files = ("loss",) if args.quick else FILES
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp) if args.quick else args.runs
        if args.run or args.quick:
            for w in worlds:
                run_sweeps(w, args.workers, runs, files, args.quick)
        path = args.out
        out = json.loads(path.read_text()) if path.exists() else {"worlds": {}}
        out["command"] = "python benchmarks/comms_verdict.py --run --world both --workers 2"
        out["cpu"] = cpu_model()
        out["python"] = sys.version.split()[0]
        for w in worlds:
            rows = collect(w, runs, files)
            out["worlds"][w] = rows
            print(f"\n### {w}\n")
            print(table(rows, COLUMNS, converged=True))
            print()
            print(table(rows, CONTEXT, converged=False))
            if args.write_doc and not args.quick:
                body = table(rows, COLUMNS, converged=True) + "\n\n"
                replace_region(DOC, f"comms-{w}", body + table(rows, CONTEXT, converged=False))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
