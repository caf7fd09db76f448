"""Verdicts that generalise: every controller on every scenario family, each guarantee as k/n.

    python benchmarks/generalisation.py --run [--world kinematic|mujoco] [--workers 1]
                                        [--runs DIR] [--write-doc] [--quick]
    python benchmarks/generalisation.py --world kinematic   # only aggregate sweeps already run

Runs (with ``--run``) the sweeps ``benchmarks/sweeps/generalisation-<family>-<world>.toml``
(families paper, teams, irregular, sparse, robots; controllers paper, guarded, lloyd,
lloyd-filtered; one drawn scenario and start per seed) through ``covcomm sweep`` into
``DIR/sweep-generalisation-<family>-<world>/`` (``--runs``, default ``runs/``; re-running
resumes) and reads each sweep's ``summary.json``: per family and controller, for each of the
five guarantees of the verdict in how many runs it held (k/n) and the worst run, H / ∫φ and the
violation after the start transient as multiples of its bound. Writes
``benchmarks/results/generalisation_<world>.json`` (with the CPU and the command) and prints
the markdown table of ``docs/generalisation.md`` (written there with ``--write-doc``). With
packet traffic on in the sweeps (the kinematic ones), the table adds the delivered fraction of
the sensed packets and the packets delivered per robot and second. A family whose sweep
directory is not under ``--runs`` keeps its entry of the results file already there (the
run stores are not committed; the file says which families it carried over).
``--quick`` (the docs' smoke test): the paper family only, one seed of 0.3 s, in a temporary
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

from ensembles import cpu_model, replace_region, run_sweep, shortened_sweep  # noqa: E402

from covcomm.sweep.aggregate import format_number  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "benchmarks" / "sweeps"
RESULTS = ROOT / "benchmarks" / "results"
DOC = ROOT / "docs" / "generalisation.md"
FAMILIES = ("paper", "teams", "irregular", "sparse", "robots")
CONTROLLERS = ("paper", "guarded", "lloyd", "lloyd-filtered")
VERDICT = (
    ("bodies_never_touch", "bodies apart"),
    ("points_2rho_apart", "points 2ρ apart"),
    ("speed_within_alpha", "speed ≤ α"),
    ("violation_bounded", "violation bounded"),
    ("coverage_converged", "converged"),
)


def run_sweeps(
    world: str, workers: int, runs: Path, families: tuple[str, ...], quick: bool
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for family in families:
            path = SWEEPS / f"generalisation-{family}-{world}.toml"
            if quick:
                path = shortened_sweep(path, Path(tmp), seeds=1, duration_s=0.3)
            run_sweep(path, runs / f"sweep-generalisation-{family}-{world}", workers=workers)


def collect(world: str, runs: Path, families: tuple[str, ...]) -> dict[str, Any]:
    """Per family, per controller: the sweep summary's verdict counts and the metrics."""
    out: dict[str, Any] = {}
    for family in families:
        path = runs / f"sweep-generalisation-{family}-{world}" / "summary.json"
        if not path.is_file():
            continue
        summary = json.loads(path.read_text())
        for point in summary["points"]:
            ctrl = point["grid"]["controller"]
            m = point["metrics"]
            out.setdefault(family, {})[ctrl] = {
                "runs": point["count"],
                "verdict": point["verdict"],
                "final_ratio": m["final_ratio"],
                "violation": m["max_violation_after_transient"],
                "violation_limit": m["violation_limit"],
                "separation": m["min_separation_over_2rho"],
                "speed": m["max_point_speed_over_alpha"],
                "delivered_fraction": m.get("delivered_fraction", {"n": 0}),
                "delivered_rate": m.get("delivered_hz_per_robot", {"n": 0}),
            }
    return out


def carried_over(
    data: dict[str, Any], earlier: Path, families: tuple[str, ...]
) -> tuple[dict[str, Any], list[str]]:
    """``data`` with the families it lacks taken from the results file ``earlier``."""
    if not earlier.is_file():
        return data, []
    old = json.loads(earlier.read_text()).get("families", {})
    kept = [f for f in families if f not in data and f in old]
    merged = {f: data[f] if f in data else old[f] for f in families if f in data or f in kept}
    return merged, kept


def _range(st: dict[str, Any], spec: str, scale: float = 1.0, bound: float | None = None) -> str:
    """median [min–max]; near ``bound`` with the digits that tell the numbers from it."""
    if not st.get("n"):
        return "—"
    med, lo, hi = (format_number(st[k] / scale, spec, bound) for k in ("median", "min", "max"))
    return f"{med} [{lo}–{hi}]"


def table(data: dict[str, Any]) -> str:
    head = ["family", "controller", "runs", *(h for _, h in VERDICT)]
    head += ["H / ∫φ", "violation / bound", "min separation / 2ρ", "max speed / α"]
    traffic = any(
        row.get("delivered_fraction", {}).get("n")
        for rows in data.values()
        for row in rows.values()
    )
    if traffic:
        head += ["delivered / sensed", "delivered, 1/(robot·s)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for family in FAMILIES:
        for ctrl in CONTROLLERS:
            row = data.get(family, {}).get(ctrl)
            if row is None:
                continue
            cells = [family, ctrl, str(row["runs"])]
            for key, _ in VERDICT:
                v = row["verdict"][key]
                cells.append(v["k_of_n"] if v["judged"] else "—")
            limit = row["violation_limit"].get("median") or 1.0
            cells += [
                _range(row["final_ratio"], ".3f"),
                _range(row["violation"], ".2g", limit),
                _range(row["separation"], ".4g", bound=1.0),
                _range(row["speed"], ".4g", bound=1.0),
            ]
            if traffic:
                cells += [
                    _range(row.get("delivered_fraction", {}), ".3f"),
                    _range(row.get("delivered_rate", {}), ".3g"),
                ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", choices=("kinematic", "mujoco"), default="kinematic")
    ap.add_argument("--run", action="store_true", help="run (or resume) the sweeps first")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--runs", type=Path, default=ROOT / "runs", help="where the sweeps go")
    ap.add_argument("--out", type=Path, default=None, help="default results/generalisation_W.json")
    ap.add_argument("--quick", action="store_true", help="paper family, 1 seed of 0.3 s")
    ap.add_argument("--write-doc", action="store_true", help="update docs/generalisation.md")
    args = ap.parse_args()
    families = ("paper",) if args.quick else FAMILIES
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp) if args.quick else args.runs
        if args.run or args.quick:
            run_sweeps(args.world, args.workers, runs, families, args.quick)
        data = collect(args.world, runs, families)
    path = args.out or RESULTS / f"generalisation_{args.world}.json"
    kept: list[str] = []
    if not args.quick:
        data, kept = carried_over(data, RESULTS / f"generalisation_{args.world}.json", families)
    text = table(data)
    print(text)
    if args.write_doc and not args.quick:
        replace_region(DOC, f"generalisation-{args.world}", text)
    result = {
        "command": f"python benchmarks/generalisation.py --run --world {args.world}",
        "cpu": cpu_model(),
        "python": sys.version.split()[0],
        "carried_over": kept,
        "families": data,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
