"""The verdict at a glance: for each condition, in how many seeds each of the paper's guarantees
held (``summary.json`` → ``verdict``), from the ensembles already run.

    python benchmarks/verdict_table.py [--claims DIR] [--realism DIR] [--comms DIR]
                                       [--robust DIR]
                                       [--out FILE.json] [--write-readme] [--quick]

Reads the run directories of ``benchmarks/paper_claims.py`` (``--claims``, default
``runs/claims``), ``benchmarks/realism.py`` (``--realism``, default ``runs/realism``) and
``benchmarks/comms_verdict.py`` (``--comms``, default ``runs``) and
``benchmarks/robust_verdict.py`` (``--robust``, default ``runs/robust``); a condition whose runs
are not there is left out. Each row is one condition in MuJoCo (the built-ins' ten seeds; realism
and communication five seeds each; robust as many as its sweep files give; starts jittered by
1 mm), each cell ``k/n``: the guarantee held
in k of the n seeds. Prints the markdown table, writes every run's verdict to
``benchmarks/results/verdict_table.json`` (or ``--out``) and, with ``--write-readme``, the table
into ``README.md`` between its ``verdict-table`` markers. A condition without runs makes it
refuse (exit 1, naming the conditions and where their runs were looked for) before writing
anything: committed results are never replaced by fewer. ``--quick`` (the docs' smoke test):
runs nothing either, and writes whatever the given directories hold to ``--out``, which must
then be another file than the committed table. ``--previous FILE.json`` (an earlier result
of this script) supplies the runs of conditions whose directories are not there, so one
re-measured ensemble (e.g. ``--robust``) can be written beside the committed others; the
robust conditions without run directories are read from ``benchmarks/robust_verdict.py``'s
committed per-run results (``--robust-results``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ensembles import complete_runs, cpu_model, replace_region  # noqa: E402

from covcomm.summary import GUARANTEES  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "benchmarks" / "results" / "verdict_table.json"

#: (row label, source, sweep directory, the resolved scenario's values that select the runs)
ROWS: tuple[tuple[str, str, str, dict[str, Any]], ...] = (
    ("paper-slow (faithful)", "claims", "paper-slow-mujoco", {}),
    ("paper-fast (faithful)", "claims", "paper-fast-mujoco", {}),
    ("guarded-slow", "claims", "guarded-slow-mujoco", {}),
    ("guarded-fast", "claims", "guarded-fast-mujoco", {}),
    ("paper-fast, latency 30 ms", "realism", "faithful-latency", {"actuation.latency_s": 0.03}),
    (
        "guarded-fast, latency 30 ms, no realism remedies",
        "realism",
        "guarded-latency",
        {"actuation.latency_s": 0.03},
    ),
    ("guarded-fast, latency 30 ms", "realism", "remedied-latency", {"actuation.latency_s": 0.03}),
    (
        "guarded-fast, latency 50 ms, no realism remedies",
        "realism",
        "guarded-latency",
        {"actuation.latency_s": 0.05},
    ),
    ("guarded-fast, latency 50 ms", "realism", "remedied-latency", {"actuation.latency_s": 0.05}),
    (
        "guarded-fast, localisation noise 3 mm, no realism remedies",
        "realism",
        "guarded-noise",
        {"localization.noise_std_m": 0.003},
    ),
    (
        "guarded-fast, localisation noise 3 mm",
        "realism",
        "remedied-noise",
        {"localization.noise_std_m": 0.003},
    ),
    (
        "guarded-fast, μ 0.4, no realism remedies",
        "realism",
        "guarded-friction",
        {"physics.friction": 0.4},
    ),
    ("guarded-fast, μ 0.4", "realism", "remedied-friction", {"physics.friction": 0.4}),
    ("guarded-fast, real e-puck (α 0.09)", "realism", "remedied-epuck", {}),
    ("guarded-slow, loss 1 − R(d)", "comms", "sweep-comms-loss-mujoco",
     {"comms.loss": "reliability"}),
    (
        "guarded-slow, loss 30 %",
        "comms",
        "sweep-comms-fixed-mujoco",
        {"comms.loss_probability": 0.3},
    ),
    ("guarded-slow, delay 5 steps", "comms", "sweep-comms-delay-mujoco", {"comms.delay_steps": 5}),
    ("guarded-slow, robot 10 silent at 10 s", "comms", "sweep-comms-silent-mujoco", {}),
    ("guarded-slow, AP 0 out 5–15 s", "comms", "sweep-comms-outage-mujoco", {}),
    ("robust-fast", "robust", "fast-ideal", {"controller": "robust"}),
    ("robust-fast, latency 30 ms + noise 1 mm", "robust", "fast-latency-noise",
     {"controller": "robust"}),
    ("robust-fast, μ 0.4", "robust", "fast-friction", {"controller": "robust"}),
    ("robust-fast, loss 10 %", "robust", "fast-loss", {"controller": "robust"}),
    ("robust-slow", "robust", "slow-ideal", {"controller": "robust"}),
    ("robust-slow, latency 30 ms + noise 1 mm", "robust", "slow-latency-noise",
     {"controller": "robust"}),
    ("robust-slow, μ 0.4", "robust", "slow-friction", {"controller": "robust"}),
    ("robust-slow, loss 10 %", "robust", "slow-loss", {"controller": "robust"}),
    ("robust, real e-puck (α 0.09)", "robust", "epuck", {"controller": "robust"}),
    ("robust, 28 robots, 4 APs", "robust", "team28", {"controller": "robust"}),
    ("guarded, 28 robots, 4 APs", "robust", "team28", {"controller": "guarded"}),
)  # fmt: skip


def _value(scenario: dict[str, Any], dotted: str) -> Any:
    node: Any = scenario
    for part in dotted.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def verdicts(sweep_dir: Path, select: dict[str, Any]) -> list[dict[str, Any]]:
    """The verdicts of the complete runs under ``sweep_dir/runs`` whose resolved scenario has
    the ``select`` values: one entry per run (its directory name, seed and verdict)."""
    return [
        {"id": name, "seed": scenario["seed"], "verdict": summary["verdict"]}
        for name, summary, scenario in complete_runs(sweep_dir)
        if summary.get("world") == "mujoco"
        and all(_value(scenario, k) == v for k, v in select.items())
    ]


def robust_results(path: Path, stem: str, controller: str) -> list[dict[str, Any]]:
    """The runs of ``controller`` in the condition ``stem`` of a robust_verdict.py result, as
    :func:`verdicts` gives them (each guarantee's holds and value)."""
    runs = json.loads(path.read_text())["conditions"].get(stem, {}).get(controller, [])
    return [
        {
            "id": r["id"],
            "seed": r["seed"],
            "verdict": {k: {"holds": r["holds"][k], "value": r["values"][k]} for k in r["holds"]},
        }
        for r in runs
    ]


def table(rows: list[tuple[str, list[dict[str, Any]]]]) -> str:
    """Markdown: one row per condition, ``k/n`` per guarantee."""
    head = ["MuJoCo, condition", *GUARANTEES.values()]
    lines = ["| " + " | ".join(head) + " |", "|---" + "|:-:" * len(GUARANTEES) + "|"]
    for label, runs in rows:
        cells = []
        for key in GUARANTEES:
            k = sum(bool(r["verdict"][key]["holds"]) for r in runs)
            cells.append(f"**{k}/{len(runs)}**" if k < len(runs) else f"{k}/{len(runs)}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--claims", type=Path, default=ROOT / "runs" / "claims")
    parser.add_argument("--realism", type=Path, default=ROOT / "runs" / "realism")
    parser.add_argument("--comms", type=Path, default=ROOT / "runs")
    parser.add_argument("--robust", type=Path, default=ROOT / "runs" / "robust")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--write-readme", action="store_true", help="update README.md")
    parser.add_argument("--quick", action="store_true", help="the same (it runs nothing)")
    parser.add_argument(
        "--previous", type=Path, help="an earlier result: the runs of conditions not found"
    )
    parser.add_argument(
        "--robust-results",
        type=Path,
        default=ROOT / "benchmarks" / "results" / "robust_verdict.json",
        help="robust_verdict.py's result: the robust conditions' runs when not found",
    )
    args = parser.parse_args()
    previous: dict[str, list[dict[str, Any]]] = {}
    if args.previous is not None:
        previous = {r["row"]: r["runs"] for r in json.loads(args.previous.read_text())["rows"]}
    base = {
        "claims": args.claims,
        "realism": args.realism,
        "comms": args.comms,
        "robust": args.robust,
    }
    rows, missing = [], []
    for label, source, sweep, select in ROWS:
        runs = verdicts(base[source] / sweep, select) or previous.get(label, [])
        if not runs and source == "robust" and args.robust_results.is_file():
            runs = robust_results(args.robust_results, sweep, select["controller"])
        if runs:
            rows.append((label, runs))
        else:
            missing.append(f"{label} ({base[source] / sweep})")
    if missing and (not args.quick or args.out.resolve() == RESULTS.resolve()):
        raise SystemExit(
            f"verdict_table: nothing written: no complete MuJoCo runs for {len(missing)} of "
            f"{len(ROWS)} conditions: {'; '.join(missing)}. Run the ensembles first (README)"
        )
    text = table(rows)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"cpu_model": cpu_model(), "rows": [{"row": r, "runs": v} for r, v in rows]}
    args.out.write_text(json.dumps(payload, indent=1) + "\n")
    print(f"wrote {args.out}")
    if args.write_readme and not args.quick:
        replace_region(README, "verdict-table", text)
        print(f"wrote {README}")


if __name__ == "__main__":
    main()
