"""Remedies under imperfect communication: the routing margin, and damping the dual step.

    python benchmarks/comms_remedies.py --run [--workers 2] [--runs DIR] [--out FILE.json]
                                        [--quick]
    python benchmarks/comms_remedies.py          # only aggregate sweeps already run

Runs (with ``--run``) ``benchmarks/sweeps/comms-{margin,margin-reliability,damping,damping-loss}
-kinematic.toml`` through ``covcomm sweep`` into ``DIR/sweep-comms-*-kinematic/`` (default
``runs/``) and, with the
kinematic verdict's own sweeps (``benchmarks/comms_verdict.py``: margin 0.002, no damping) as
the reference rows, prints per (loss, delay, margin, damping) the median [min–max] over 5 seeds
of the verdict's columns. Writes ``benchmarks/results/comms_remedies.json`` (or ``--out``).
``--quick`` (the docs' smoke test): the damping sweep only, one seed of 0.3 s, in a temporary
directory.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from comms_verdict import COLUMNS, CONTEXT, ROOT, SWEEPS, _stat, complete_runs  # noqa: E402
from ensembles import cpu_model, replace_region, run_sweep, shortened_sweep  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
REMEDIES = ("margin", "margin-reliability", "damping", "damping-loss")
#: The verdict's sweeps that hold the reference rows.
REFERENCE = ("loss", "fixed", "delay")


def setting(sc: dict[str, Any]) -> tuple[str, float, int, bool]:
    """(loss, delay steps, margin, damping) of a resolved scenario; loss names the fixed
    probability."""
    c = sc["comms"]
    loss = c["loss"] if c["loss"] != "fixed" else f"fixed {round(100 * c['loss_probability'])} %"
    return loss, c["delay_steps"], sc["routing"]["margin"], c["dual_damping"]


def collect(runs_dir: Path) -> dict[tuple, list[dict[str, Any]]]:
    out: dict[tuple, list[dict[str, Any]]] = {}
    for stem in (*REMEDIES, *REFERENCE):
        for sc, entry in complete_runs(runs_dir / f"sweep-comms-{stem}-kinematic"):
            out.setdefault(setting(sc), []).append(entry)
    return out


def table(rows: dict[tuple, list[dict[str, Any]]]) -> str:
    cols = [c for c in COLUMNS + CONTEXT if c[0] in ("violation", "violation_time", "delivered",
                                                      "max_queue", "final_ratio")]  # fmt: skip
    head = ["loss", "delay", "margin", "damping", "runs", *(c[1] for c in cols), "converged"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(rows, key=lambda k: (k[0], k[1], k[3], k[2])):
        if key[0] == "none" and key[1] == 0:
            continue
        runs = rows[key]
        cells = [key[0], str(key[1]), f"{key[2]:g}", "yes" if key[3] else "no", str(len(runs))]
        cells += [_stat([r[c[0]] for r in runs], c[3]) for c in cols]
        cells.append(f"{sum(r['converged'] for r in runs)}/{len(runs)}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="store_true", help="run (or resume) the sweeps first")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=Path, default=ROOT / "runs", help="where the sweeps are")
    ap.add_argument("--out", type=Path, default=RESULTS / "comms_remedies.json")
    ap.add_argument("--quick", action="store_true", help="damping sweep, 1 seed of 0.3 s")
    ap.add_argument("--write-doc", action="store_true", help="update docs/communication.md")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp) if args.quick else args.runs
        if args.run or args.quick:
            for stem in ("damping",) if args.quick else REMEDIES:
                path = SWEEPS / f"comms-{stem}-kinematic.toml"
                if args.quick:
                    path = shortened_sweep(path, Path(tmp), seeds=1, duration_s=0.3)
                run_sweep(path, runs / f"sweep-comms-{stem}-kinematic", workers=args.workers)
        rows = collect(runs)
    print(table(rows))
    if args.write_doc and not args.quick:
        replace_region(ROOT / "docs" / "communication.md", "comms-remedies", table(rows))
    path = args.out
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {
        "command": "python benchmarks/comms_remedies.py --run --workers 2",
        "cpu": cpu_model(),
        "rows": [
            {"loss": k[0], "delay_steps": k[1], "margin": k[2], "dual_damping": k[3], "runs": v}
            for k, v in sorted(rows.items(), key=lambda kv: str(kv[0]))
        ],
    }
    path.write_text(json.dumps(data, indent=1) + "\n")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
