"""The outputs reference (``docs/outputs.md``), generated from the declarations in the code.

Every file of a run directory and of a sweep directory, every key of ``summary.json``
(:data:`covcomm.summary.SUMMARY`), every array of ``timeseries.npz``
(:data:`covcomm.sinks.timeseries.SERIES` and ``CONSTANTS``, with the instant each refers to) and
every column of ``sweep.csv`` (:data:`covcomm.sweep.aggregate.METRICS`). A test regenerates the
file and fails if it drifts::

    python -m covcomm.outputs_doc --write docs/outputs.md
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from covcomm.rundir import RESERVE_BYTES
from covcomm.sinks.timeseries import CONSTANTS, SERIES, Array
from covcomm.summary import GUARANTEES, SUMMARY, Key
from covcomm.sweep.spec import MAX_RUNS

__all__ = ["RUN_FILES", "SWEEP_FILES", "main", "outputs_markdown"]

#: (file, written, what it holds) of a run directory.
RUN_FILES: tuple[tuple[str, str, str], ...] = (
    ("scenario.toml", "first", "the fully resolved scenario; `covcomm run RUN_DIR/scenario.toml` "
     "repeats the run"),
    ("scene.xml", "at the start (MuJoCo)", "the compiled MuJoCo world, robots at the start, full "
     "state as keyframe `saved` (6 significant digits); "
     "`python -m mujoco.viewer --mjcf RUN_DIR/scene.xml`"),
    ("timeseries.npz", "when the loop ends", "one row per control step (below); rows that "
     "reached the disk survive an interrupt; if it could not be written (a full disk), the "
     "raw rows stay in `.timeseries.partial/`"),
    ("trace.rrd", "during the loop", "the rerun recording (`rerun RUN_DIR/trace.rrd`): arena, "
     "density, APs, robots, Voronoi and safe cells, links ∝ T_ij R_ij, contacts, plots"),
    ("figures/*.png", "after the loop", "coverage, constraint (symlog; the deepest violators "
     "named, the verdict's bound drawn), rates, multipliers (symlog, wind-up marked), "
     "stationary, network snapshots, safety (body gap, contacts, separation, speed); all or "
     "none (drawn into a hidden folder first); not with `covcomm run --no-figures`, nor after "
     "an interrupt (the run ends at once); `covcomm report RUN_DIR` (re)draws them"),
    ("summary.json", "last (atomically)", "how the run ended and what it measured (below); "
     "its `status` matches the exit code and the files present. Every end of a run after its "
     "directory is claimed (a signal at any instant, an error, a full disk) writes it; when "
     "even it cannot be written, the command's one error line names it and what is on disk"),
    (".covcomm.lock", "from the claim to the release", "the owner's pid, host and start time, "
     f"allocated {RESERVE_BYTES >> 20} MiB long (less on a nearly full disk): the room "
     "`summary.json` is written into, given back just before; "
     "left by a run killed with SIGKILL or a power loss, and then `--force` takes the "
     "directory over once that owner is gone from this host (never a live one's)"),
    ("video.mp4", "by `covcomm render RUN_DIR`", "H.264 replay from above: walls, masts, the "
     "density on the floor, Voronoi cells, the ρ-shrunk safe cells (blue), links with R_ij > 0 "
     "(∝ R_ij: per-step T_ij is not recorded), robots (white moving, magenta stationary); "
     "above the arena t, H/∫φ, the smallest separation / 2ρ and the violation (now and so "
     "far), below it the legend"),
)  # fmt: skip

#: The verdict's keys: (value, limit, unit), in :data:`~covcomm.summary.GUARANTEES` order.
VERDICT_KEYS: dict[str, tuple[str, str, str]] = {
    "bodies_never_touch": ("smallest body gap (chassis, or disc in the kinematic world, to "
                           "another body, a wall or a mast); holds when no contact event was "
                           "recorded", "0", "m"),
    "points_2rho_apart": ("smallest distance between two controlled points", "2ρ "
                          "(2 · `motion.safety_margin_m`)", "m"),
    "speed_within_alpha": ("fastest controlled point", "α (`motion.speed_mps`)", "m/s"),
    "violation_bounded": ("max_i max(0, −c_i) after the first `verdict.transient_s` (1 s); "
                          "not held while a step after it could not be scored",
                          "`verdict.violation_fraction` (10 %) × ∫φ / N", "—"),
    "coverage_converged": ("the time the strict convergence test was met (null: not met)",
                           "null", "s"),
}  # fmt: skip

_MAX_RUNS = f"{MAX_RUNS:,}".replace(",", " ")

#: (file, what it holds) of a sweep directory.
SWEEP_FILES: tuple[tuple[str, str], ...] = (
    ("sweep.toml", "the sweep file as given (its runs must not change on a resume); its "
     "format: [docs/sweeps.md](sweeps.md); at most "
     f"{_MAX_RUNS} runs (grid points × seeds: `covcomm.sweep.spec.MAX_RUNS`), counted before "
     "any is built; a larger study is several sweeps"),
    ("plan.json", "the sweep as planned: its source, base scenario, world, duration, seeds, "
     "grid and set, and every run (id, grid point, grid values, seed); written before the "
     "first run, read by a resume and by `covcomm report SWEEP_DIR`"),
    (".lock", "an advisory lock (flock) held while a sweep or a report works on the directory: "
     "a second `covcomm sweep` or `covcomm report` on it is refused, exit 2; it stays "
     "behind, empty, when they end"),
    (".staging/", "runs being written; each is renamed to `runs/<id>/` when it ends, so a run "
     "directory appears whole or not at all (emptied when a sweep starts)"),
    ("runs/<id>/", "one ordinary run directory per (grid point, seed), without figures; the id "
     "shows the grid values and the seed, e.g. `speed_mps=0.3,seed=3`"),
    ("runs/<id>/failure.json", "a failed run's error and traceback"),
    ("sweep.csv", "one row per run (columns below)"),
    ("summary.json", "per grid point: count of complete runs, seeds of failed ones, `verdict` "
     "(per guarantee: `held`, `judged`, `runs`, `k_of_n`, `worst_id`, `worst_seed`, "
     "`worst_holds`, `worst_margin`, `worst_value`), and per metric n, median, q1, q3, min, "
     "max, mean and the seeds of the min and max"),
    ("table.md", "per grid point each guarantee as k/n and the headline metrics, median "
     "[min–max] (near a bound with the digits that tell them from it); below, the worst run "
     "of each guarantee that broke"),
    ("figures/", "`vs_<key>.png` (a metric against one grid key: median, quartiles, min–max, "
     "every run, the bound dashed), `heatmap_<a>__<b>.png`, `ensemble.png` (no grid), "
     "`verdicts.png` (each guarantee's k/n per grid point, the worst seed); "
     "`covcomm report SWEEP_DIR` redraws them"),
)  # fmt: skip


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _shape(a: Array) -> str:
    return "()" if not a.shape else "(" + ", ".join(str(d) for d in a.shape) + ")"


def _arrays(rows: Sequence[Array]) -> list[str]:
    out = ["| array | dtype | shape | unit | refers to | written | meaning |",
           "|---|---|---|---|---|---|---|"]  # fmt: skip
    for a in rows:
        out.append(
            f"| `{a.name}` | {a.dtype} | {_shape(a)} | {_cell(a.unit)} | {_cell(a.instant)} "
            f"| {_cell(a.when)} | {_cell(a.description)} |"
        )
    return out


def _when(k: Key) -> str:
    return k.description if k.when == "always" else f"({k.when}) {k.description}"


def outputs_markdown() -> str:
    """The whole of ``docs/outputs.md``."""
    from covcomm.sweep.aggregate import METRICS, TIMING

    lines = [
        "# Outputs reference",
        "",
        "Generated from the code (`python -m covcomm.outputs_doc --write docs/outputs.md`);",
        "a test fails if this file drifts from it.",
        "",
        "## The run directory",
        "",
        "| file | written | holds |",
        "|---|---|---|",
        *(f"| `{f}` | {_cell(w)} | {_cell(d)} |" for f, w, d in RUN_FILES),
        "",
        "## summary.json",
        "",
        "Keys in file order; `*` stands for any name. Interval and state semantics as in the",
        "time series below.",
        "",
        "| key | type | unit | meaning |",
        "|---|---|---|---|",
        *(f"| `{k.path}` | {k.type} | {_cell(k.unit)} | {_cell(_when(k))} |" for k in SUMMARY),
        "",
        "## The verdict",
        "",
        "`summary.json` `verdict` holds one entry per guarantee, always these five keys, each",
        "`{holds, value, limit, margin, unit, says}` (`holds` null: nothing to judge). The",
        "bounds come from the scenario (`[verdict]`, `motion`); `margin` is signed, > 0 held.",
        "",
        "| key | printed as | value | limit | unit |",
        "|---|---|---|---|---|",
        *(
            f"| `{k}` | {GUARANTEES[k]} | {_cell(v)} | {_cell(lim)} | {u} |"
            for k, (v, lim, u) in VERDICT_KEYS.items()
        ),  # fmt: skip
        "",
        "## timeseries.npz",
        "",
        "Row k is control step k. *t_k*: a state at the row's time `t[k]` (what the controller",
        "saw and computed from it, and the chassis); *[t_k, t_k+Δt]*: over the control interval",
        "that starts at `t[k]`, every physics step included; *t_k+Δt*: at its end. S rows, N",
        "robots, K access points, L links.",
        "",
        *_arrays(SERIES),
        "",
        "Written once, when the run ends:",
        "",
        *_arrays(CONSTANTS),
        "",
        "## The sweep directory (`covcomm sweep`)",
        "",
        "| file | holds |",
        "|---|---|",
        *(f"| `{f}` | {_cell(d)} |" for f, d in SWEEP_FILES),
        "",
        "### sweep.csv",
        "",
        "`id`, the grid keys (full dotted paths), `seed`, `status` (complete, failed,",
        "interrupted, pending), `error`, then one column per metric (empty when the run does",
        "not report it), then per guarantee of the verdict `holds_<key>` (true, false, empty:",
        "not judged) and `margin_<key>`, then the wall-clock columns (the only ones that",
        "differ between two executions of one sweep):",
        "",
        "| column | meaning |",
        "|---|---|",
        *(f"| `{m.name}` | {_cell(m.description)} |" for m in METRICS + TIMING),
        "",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m covcomm.outputs_doc [--write FILE]``; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m covcomm.outputs_doc", description="Print or write the outputs reference."
    )
    parser.add_argument("--write", type=Path, metavar="FILE", help="write it to FILE")
    args = parser.parse_args(argv)
    text = outputs_markdown()
    if args.write is None:
        sys.stdout.write(text)
        return 0
    old = args.write.read_text(encoding="utf-8") if args.write.exists() else None
    if old != text:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(text, encoding="utf-8")
    print(f"{args.write}: outputs reference {'updated' if old != text else 'up to date'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
