"""The verdict of docs/robust.md: paper, guarded and robust, MuJoCo, per condition, as k/n.

Runs (with ``--run``; finished runs are kept) the sweeps ``benchmarks/sweeps/robust-*-mujoco.toml``
one after another into ``--runs``, reads every complete run's ``summary.json`` and writes, per
condition and controller, how many runs kept each of the five guarantees of the verdict, how
many kept all five, the median H/∫φ and convergence time, and robust's median H/∫φ over
guarded's; ``--write-doc`` fills the table of docs/robust.md.

    python benchmarks/robust_verdict.py --run --write-doc

``--controllers robust --previous benchmarks/results/robust_verdict.json`` runs only the named
controllers (their grid cut to them) and takes the other controllers' runs from an earlier
result where ``--runs`` has none: what re-measures a changed controller without re-running the
unchanged ones; ``--conditions`` runs only some conditions' sweeps.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from ensembles import complete_runs as sweep_runs
from ensembles import cpu_model, replace_region, run_sweep, shortened_sweep

ROOT = Path(__file__).resolve().parent.parent
SWEEPS = ROOT / "benchmarks" / "sweeps"
RESULTS = ROOT / "benchmarks" / "results"
DOC = ROOT / "docs" / "robust.md"

#: Condition stem of the sweep file → the row's label.
CONDITIONS = {
    "fast-ideal": "paper-fast, ideal",
    "fast-latency-noise": "paper-fast, latency 30 ms + noise 1 mm",
    "fast-friction": "paper-fast, μ = 0.4",
    "fast-loss": "paper-fast, fixed loss 10 %",
    "slow-ideal": "paper-slow, ideal",
    "slow-latency-noise": "paper-slow, latency 30 ms + noise 1 mm",
    "slow-friction": "paper-slow, μ = 0.4",
    "slow-loss": "paper-slow, fixed loss 10 %",
    "epuck": "real e-puck, α = 0.09 m/s",
    "team28": "28 robots, 2√2 m square, 4 APs, α = 0.5 m/s",
}
CONTROLLERS = ("paper", "guarded", "robust")
#: The scenario families (docs/generalisation.md) robust is run on, ideal, against guarded's
#: runs of the same draws (benchmarks/results/generalisation_mujoco.json).
FAMILIES = ("paper", "robots", "irregular", "teams", "sparse")
GENERALISATION = RESULTS / "generalisation_mujoco.json"
GUARANTEES = (
    ("bodies_never_touch", "bodies apart"),
    ("points_2rho_apart", "points ≥ 2ρ"),
    ("speed_within_alpha", "speed ≤ α"),
    ("violation_bounded", "violation bounded"),
    ("coverage_converged", "converged"),
)


def sweep_file(stem: str) -> Path:
    return SWEEPS / f"robust-{stem}-mujoco.toml"


def family_stem(family: str) -> str:
    """The sweep stem and run folder of robust on a family: ``family-NAME``."""
    return f"family-{family}"


def families_table(runs_dir: Path, generalisation: Path) -> tuple[str, dict[str, Any]]:
    """Markdown: per family, guarded's k/n (from the generalisation results) and robust's
    (from ``runs_dir/family-NAME``), with the median H/∫φ; and robust's runs by family."""
    head = ["family", "controller", "runs", *(label for _, label in GUARANTEES)]
    head += ["all five", "H/∫φ (median)", "H vs guarded"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    other = json.loads(generalisation.read_text())["families"] if generalisation.is_file() else {}
    runs_by: dict[str, Any] = {}
    for family in FAMILIES:
        runs = [
            r for r in complete_runs(runs_dir / family_stem(family)) if r["controller"] == "robust"
        ]
        runs_by[family] = runs
        g = other.get(family, {}).get("guarded")
        g_h = g["final_ratio"]["median"] if g else None
        if g:
            cells = [family, "guarded", str(g["runs"])]
            cells += [g["verdict"][k]["k_of_n"] for k, _ in GUARANTEES]
            cells += ["—", f"{g_h:.4f}", "1.0000"]
            lines.append("| " + " | ".join(cells) + " |")
        if runs:
            n = len(runs)
            h = float(np.median([r["final_ratio"] for r in runs]))
            cells = ["" if g else family, "robust", str(n)]
            cells += [f"{sum(r['holds'][k] for r in runs)}/{n}" for k, _ in GUARANTEES]
            cells.append(f"{sum(all(r['holds'].values()) for r in runs)}/{n}")
            cells += [f"{h:.4f}", f"{h / g_h:.4f}" if g_h else "—"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines), runs_by


def complete_runs(sweep_dir: Path) -> list[dict[str, Any]]:
    """Every complete run under ``sweep_dir/runs``: controller, seed, verdict, H/∫φ, times."""
    out = []
    for name, s, sc in sweep_runs(sweep_dir):
        v = s["verdict"]
        out.append(
            {
                "id": name,
                "controller": sc.get("controller", "paper"),
                "seed": sc["seed"],
                "holds": {k: bool(v[k]["holds"]) for k, _ in GUARANTEES},
                "values": {k: v[k]["value"] for k, _ in GUARANTEES},
                "final_ratio": s["coverage"]["final_ratio"],
                "convergence_time_s": s["convergence_time_s"],
                "max_point_speed_over_alpha": s["speed"]["max_point_speed_mps"]
                / s["speed"]["alpha_mps"],
            }
        )
    return out


def collect(
    runs_dir: Path,
    previous: dict[str, dict[str, list[dict[str, Any]]]] | None = None,
    measured: tuple[str, ...] = CONTROLLERS,
) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """condition → controller → runs: the ``measured`` controllers' from ``runs_dir`` only;
    each other controller's from ``runs_dir`` where it has runs there, else from ``previous``
    (an earlier result's ``conditions``)."""
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for stem in CONDITIONS:
        runs = complete_runs(runs_dir / stem)
        old = (previous or {}).get(stem, {})
        out[stem] = {}
        for c in CONTROLLERS:
            found = [r for r in runs if r["controller"] == c]
            out[stem][c] = found if (c in measured or found) else old.get(c, [])
    return out


def only_controllers(path: Path, into: Path, controllers: tuple[str, ...]) -> Path:
    """A copy of the sweep file ``path`` in ``into`` whose grid runs only ``controllers``."""
    listed = ", ".join(f'"{c}"' for c in controllers)
    text, found = re.subn(
        r"(?m)^controller = \[.*\]$", f"controller = [{listed}]", path.read_text()
    )
    if found != 1:
        raise SystemExit(f"{path}: no single controller = [...] line in its grid")
    # A scenario file named relative to the sweep file stays the same file from the copy.
    text = re.sub(
        r'(?m)^scenario = "([^"]+\.toml)"$',
        lambda m: f'scenario = "{(path.parent / m.group(1)).resolve()}"',
        text,
    )
    cut = into / path.name
    cut.write_text(text)
    return cut


def table(rows: dict[str, dict[str, list[dict[str, Any]]]]) -> str:
    head = ["condition", "controller", *(label for _, label in GUARANTEES)]
    head += ["all five", "H/∫φ (median)", "converged at, s (median)", "H vs guarded"]
    head += ["point speed / α (max)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for stem, label in CONDITIONS.items():
        by = rows.get(stem, {})
        guarded_h = [r["final_ratio"] for r in by.get("guarded", [])]
        for c in CONTROLLERS:
            runs = by.get(c, [])
            if not runs:
                continue
            n = len(runs)
            cells = [label if c == CONTROLLERS[0] else "", c]
            cells += [f"{sum(r['holds'][k] for r in runs)}/{n}" for k, _ in GUARANTEES]
            cells.append(f"{sum(all(r['holds'].values()) for r in runs)}/{n}")
            h = float(np.median([r["final_ratio"] for r in runs]))
            cells.append(f"{h:.4f}")
            times = [r["convergence_time_s"] for r in runs if r["convergence_time_s"] is not None]
            cells.append(f"{np.median(times):.2f}" if times else "—")
            cells.append(f"{h / float(np.median(guarded_h)):.4f}" if guarded_h else "—")
            cells.append(f"{max(r['max_point_speed_over_alpha'] for r in runs):.3f}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def broken(rows: dict[str, dict[str, list[dict[str, Any]]]], controller: str) -> str:
    """Every run of ``controller`` that broke a guarantee: condition, seed, what broke."""
    lines = []
    for stem, label in CONDITIONS.items():
        for r in rows.get(stem, {}).get(controller, []):
            bad = [k for k, _ in GUARANTEES if not r["holds"][k]]
            if bad:
                what = ", ".join(
                    f"{k} ({r['values'][k]:.4g})" if r["values"][k] is not None else k for k in bad
                )
                lines.append(f"- {label}, seed {r['seed']}: {what}")
    return "\n".join(lines) if lines else "- none"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="store_true", help="run (or resume) the sweeps first")
    ap.add_argument("--runs", type=Path, default=ROOT / "runs" / "robust")
    ap.add_argument("--out", type=Path, default=RESULTS / "robust_verdict.json")
    ap.add_argument("--write-doc", action="store_true", help="update docs/robust.md")
    ap.add_argument("--quick", action="store_true", help="the ideal fast sweep, 1 seed of 0.3 s")
    ap.add_argument(
        "--controllers",
        nargs="+",
        choices=CONTROLLERS,
        default=list(CONTROLLERS),
        help="run and read only these controllers (the others from --previous)",
    )
    ap.add_argument("--previous", type=Path, help="an earlier result for the other controllers")
    ap.add_argument(
        "--conditions",
        nargs="+",
        choices=list(CONDITIONS),
        default=list(CONDITIONS),
        help="run only these conditions' sweeps (every condition is read)",
    )
    ap.add_argument(
        "--families",
        action="store_true",
        help="run robust on the scenario families too (benchmarks/sweeps/robust-family-*)",
    )
    args = ap.parse_args()
    measured = tuple(args.controllers)
    previous = None
    if args.previous is not None:
        previous = json.loads(args.previous.read_text())["conditions"]
    elif measured != CONTROLLERS:
        raise SystemExit("--controllers without all three needs --previous for the others")
    with tempfile.TemporaryDirectory() as tmp:
        runs_dir = Path(tmp) if args.quick else args.runs
        stems = ("fast-ideal",) if args.quick else tuple(args.conditions)
        if args.run or args.quick:
            for stem in stems:
                path = sweep_file(stem)
                if args.quick:
                    path = shortened_sweep(path, Path(tmp), seeds=1, duration_s=0.3)
                if measured != CONTROLLERS:
                    path = only_controllers(path, Path(tmp), measured)
                run_sweep(path, runs_dir / stem)
        if args.run and args.families:
            for family in FAMILIES:
                path = SWEEPS / f"robust-{family_stem(family)}-mujoco.toml"
                run_sweep(path, runs_dir / family_stem(family))
        rows = collect(runs_dir, previous, measured)
        fam_table, fam_runs = families_table(runs_dir, GENERALISATION)
        if not any(fam_runs.values()) and args.previous is not None:
            fam_runs = json.loads(args.previous.read_text()).get("families", {})
            fam_table = None
    if args.quick:
        args.write_doc = False
    print(table(rows))
    print("\nrobust's broken guarantees:\n" + broken(rows, "robust"))
    if fam_table:
        print("\n" + fam_table)
    if args.write_doc:
        replace_region(DOC, "robust-verdict", table(rows))
        replace_region(DOC, "robust-broken", broken(rows, "robust"))
        if fam_table:
            replace_region(DOC, "robust-families", fam_table)
    result = {
        "command": "python benchmarks/robust_verdict.py --run --families --write-doc",
        "cpu": cpu_model(),
        "python": sys.version.split()[0],
        "conditions": rows,
        "families": fam_runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
