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

from covcomm.sinks.timeseries import CONSTANTS, SERIES, Array
from covcomm.summary import SUMMARY, Key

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
    ("figures/*.png", "after the loop", "coverage, constraint (symlog), rates, multipliers, "
     "stationary, network snapshots, safety (body gap, contacts, separation, speed); all or "
     "none (drawn into a hidden folder first); not with `covcomm run --no-figures`; "
     "`covcomm report RUN_DIR` (re)draws them"),
    ("summary.json", "last (atomically)", "how the run ended and what it measured (below); "
     "its `status` matches the exit code and the files present"),
    ("video.mp4", "by `covcomm render RUN_DIR`", "H.264 replay from above: walls, masts, the "
     "density on the floor, Voronoi cells, links with R_ij > 0 (∝ R_ij: per-step T_ij is not "
     "recorded), robots"),
)  # fmt: skip

#: (file, what it holds) of a sweep directory.
SWEEP_FILES: tuple[tuple[str, str], ...] = (
    ("sweep.toml", "the sweep file as given (its runs must not change on a resume)"),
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
