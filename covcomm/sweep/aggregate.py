"""Aggregation of a sweep: ``sweep.csv``, ``summary.json`` and ``table.md`` from its runs.

Every metric is read from a run's ``summary.json`` (``docs/outputs.md`` documents the keys);
``max_violation_after_transient`` is the violation once the dual iteration has built routes
(after ``verdict.transient_s``, 1 s by default; empty for a run no longer than that).
Ratios are dimensionless (``min_separation_over_2rho`` = min point separation / 2ρ,
``max_point_speed_over_alpha`` = max point speed / α). A metric the run does not report (a
kinematic run has no tracking error, a run never all feasible has no violation after
feasibility) is an empty cell, and not counted in the statistics.

``sweep.csv`` has one row per planned run, in grid order then seed: ``id``, the grid keys (full
dotted paths), ``seed``, ``status`` (``complete``, ``failed``, ``interrupted`` or ``pending``),
``error``, the metrics of :data:`METRICS`, then the timing columns :data:`TIMING` (wall clock;
the only columns that legitimately differ between two executions of the same sweep). Floats are
written exactly (shortest repr), booleans as ``true``/``false``.

``summary.json``: the sweep, the counts of runs by status, the metric descriptions, and per grid
point the ``count`` of complete runs, the seeds of failed ones, the ``verdict``: for each of the
five guarantees (:data:`VERDICT_KEYS`) in how many runs it ``held`` out of those that judged it
(``k_of_n``, the README's format) and its worst run (``worst_id``, ``worst_seed``,
``worst_margin``, ``worst_value``), and for each metric ``n``, ``median``, ``q1``, ``q3``
(quartiles, linear interpolation), ``min``, ``max``, ``mean``, and the seeds of the minimum and
maximum (the worst run is one command away).

``table.md`` prints numbers near a bound (the ratios to 2ρ and α) with as many digits as it
takes to tell them from it: a separation of 1.0000086·2ρ never shows as 1.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covcomm.summary import GUARANTEES
from covcomm.sweep.store import FAILURE, read_json, run_state

__all__ = [
    "HEADLINE",
    "METRICS",
    "TIMING",
    "VERDICT_KEYS",
    "Metric",
    "collect",
    "csv_text",
    "format_number",
    "markdown_table",
    "ordered",
    "run_row",
    "summarize",
]


@dataclass(frozen=True)
class Metric:
    """A per-run number and how to read it from ``summary.json`` (``s``)."""

    name: str
    description: str
    read: Callable[[dict[str, Any]], Any]
    fmt: str = ".4g"
    #: The guarantee's bound in the metric's unit (1 for ratios to 2ρ and α): printed numbers
    #: get as many digits as it takes to tell them from it.
    bound: float | None = None


def _get(*path: str) -> Callable[[dict[str, Any]], Any]:
    def read(s: dict[str, Any]) -> Any:
        v: Any = s
        for p in path:
            if not isinstance(v, dict) or p not in v:
                return None
            v = v[p]
        return v

    return read


def _ratio(num: Callable[[dict], Any], den: Callable[[dict], Any]) -> Callable[[dict], Any]:
    def read(s: dict[str, Any]) -> Any:
        a, b = num(s), den(s)
        return None if a is None or not b else a / b

    return read


def _contacts(s: dict[str, Any]) -> Any:
    c = _get("safety", "contacts")(s)
    return None if not isinstance(c, dict) else sum(int(v) for v in c.values())


def _per_robot_s(count: str) -> Callable[[dict[str, Any]], Any]:
    """``traffic.<count>`` per robot per simulated second (robots: the per-robot list)."""

    def read(s: dict[str, Any]) -> Any:
        packets, t = _get("traffic", count)(s), _get("sim_time_s")(s)
        robots = _get("traffic", "robot_max_queue")(s)
        if packets is None or not t or not isinstance(robots, list) or not robots:
            return None
        return packets / (t * len(robots))

    return read


METRICS: tuple[Metric, ...] = (
    Metric("final_ratio", "H final / ∫φ", _get("coverage", "final_ratio")),
    Metric("converged", "converged (strict criterion)", _get("converged")),
    Metric("convergence_time_s", "convergence time, s", _get("convergence_time_s"), ".3g"),
    Metric("contacts", "contact events, all kinds", _contacts, "d"),
    Metric(
        "contacts_robot_robot", "robot–robot contacts", _get("safety", "contacts", "robot_robot")
    ),
    Metric("contacts_robot_wall", "robot–wall contacts", _get("safety", "contacts", "robot_wall")),
    Metric("contacts_robot_ap", "robot–AP contacts", _get("safety", "contacts", "robot_ap")),
    Metric(
        "min_separation_over_2rho",
        "min point separation / 2ρ",
        _ratio(_get("safety", "min_point_separation_m"), _get("safety", "two_rho_m")),
        bound=1.0,
    ),
    Metric("min_body_gap_m", "min body gap, m", _get("safety", "min_body_gap_m")),
    Metric(
        "max_point_speed_over_alpha",
        "max point speed / α",
        _ratio(_get("speed", "max_point_speed_mps"), _get("speed", "alpha_mps")),
        bound=1.0,
    ),
    Metric(
        "max_body_speed_over_alpha",
        "max chassis speed / α",
        _ratio(_get("speed", "max_body_speed_mps"), _get("speed", "alpha_mps")),
        bound=1.0,
    ),
    Metric("max_tracking_error_m", "max tracking error, m", _get("tracking", "max_error_m")),
    Metric(
        "max_violation",
        "max violation max(0, −c_i), whole run",
        _get("communication", "max_violation"),
        ".3g",
    ),
    Metric(
        "max_violation_after_transient",
        "max violation after the start transient",
        _get("communication", "max_violation_after_transient"),
        ".3g",
    ),
    Metric(
        "max_violation_after_feasible",
        "max violation after the first all-feasible step",
        _get("communication", "max_violation_after_feasible"),
        ".3g",
    ),
    Metric(
        "first_feasible_s",
        "first all-feasible step, s",
        _get("communication", "first_feasible_s"),
        ".3g",
    ),
    Metric(
        "violation_time_fraction",
        "fraction of robot-steps in violation",
        _get("communication", "violation_time_fraction"),
        ".3g",
    ),
    Metric(
        "time_outside_safe_robot_s",
        "time outside the safe cells, robot·s",
        _get("safety", "time_outside_safe_robot_s"),
        ".3g",
    ),
    Metric(
        "robots_outside_safe",
        "robots ever outside their safe cell",
        _get("safety", "robots_outside_safe"),
        "d",
    ),
    Metric(
        "max_stuck_s", "longest time a robot was stuck, s", _get("solver", "max_stuck_s"), ".3g"
    ),
    Metric(
        "robots_stuck_over_0p5s",
        "robots stuck > 0.5 s",
        _get("solver", "robots_stuck_over_0p5s"),
        "d",
    ),
    Metric(
        "mean_stationary_fraction",
        "mean stationary fraction",
        _get("mean_stationary_fraction"),
        ".3f",
    ),
    Metric(
        "chatter_switches_per_s",
        "moving ⇄ stationary switches per robot per s",
        _get("chatter_switches_per_s"),
        ".3g",
    ),
    Metric("qp_infeasible", "infeasible QPs", _get("solver", "qp_infeasible"), "d"),
    Metric("qp_failures", "failed QPs", _get("solver", "qp_failures"), "d"),
    Metric(
        "delivered_fraction",
        "traffic delivered fraction",
        _get("traffic", "delivered_fraction"),
        ".3g",
    ),
    Metric(
        "generated_hz_per_robot",
        "traffic: packets sensed per robot per second",
        _per_robot_s("generated"),
        ".4g",
    ),
    Metric(
        "delivered_hz_per_robot",
        "traffic: packets delivered to an AP per robot per second",
        _per_robot_s("delivered"),
        ".4g",
    ),
    Metric("sim_time_s", "simulated time, s", _get("sim_time_s"), ".4g"),
    Metric(
        "violation_limit",
        "the violation bound verdict.violation_fraction × ∫φ / N",
        _get("verdict", "violation_bounded", "limit"),
        ".3g",
    ),
)
#: The verdict's guarantees (:data:`covcomm.summary.GUARANTEES`): per run ``holds_<key>``
#: (true/false, empty: not judged) and ``margin_<key>`` in ``sweep.csv``; per grid point
#: ``k/n`` and the worst run in ``summary.json`` and ``table.md``.
VERDICT_KEYS: tuple[str, ...] = tuple(GUARANTEES)
_VERDICT_SHORT = {
    "bodies_never_touch": "bodies apart",
    "points_2rho_apart": "points 2ρ apart",
    "speed_within_alpha": "speed ≤ α",
    "violation_bounded": "violation bounded",
    "coverage_converged": "converged",
}
#: Wall-clock columns: they differ between executions of the same runs.
TIMING: tuple[Metric, ...] = (
    Metric("wall_time_s", "wall clock of the run loop, s", _get("wall_time_s"), ".3g"),
    Metric("real_time_factor", "simulated / wall time", _get("real_time_factor"), ".3g"),
)
#: The metrics of the figures and of ``table.md``.
HEADLINE = (
    "final_ratio",
    "min_separation_over_2rho",
    "max_point_speed_over_alpha",
    "max_violation_after_transient",
    "time_outside_safe_robot_s",
    "contacts",
)
_BY_NAME = {m.name: m for m in METRICS + TIMING}


def run_row(run: dict[str, Any], runs_dir: Path, grid_keys: Sequence[str]) -> dict[str, Any]:
    """The ``sweep.csv`` row of a planned run (``plan.json`` entry) from its run directory."""
    d = runs_dir / run["id"]
    state = run_state(d)
    row: dict[str, Any] = {"id": run["id"]}
    row.update({k: run["grid"].get(k) for k in grid_keys})
    row["seed"] = run["seed"]
    row["status"] = "pending" if state == "missing" else state
    row["error"] = None
    if state == "failed":
        failure = read_json(d / FAILURE) or {}
        summary = read_json(d / "summary.json") or {}
        row["error"] = failure.get("error") or summary.get("error") or "failed"
    elif state == "interrupted":
        row["error"] = "interrupted"
    summary = read_json(d / "summary.json") if state == "complete" else None
    for m in METRICS + TIMING:
        row[m.name] = None if summary is None else m.read(summary)
    for key in VERDICT_KEYS:
        entry = _get("verdict", key)(summary) if summary is not None else None
        entry = entry if isinstance(entry, dict) else {}
        row[f"holds_{key}"] = entry.get("holds")
        row[f"margin_{key}"] = entry.get("margin")
        row[f"value_{key}"] = entry.get("value")
    return row


def _verdict_columns() -> list[str]:
    return [f"{kind}_{key}" for key in VERDICT_KEYS for kind in ("holds", "margin")]


def collect(
    root: Path, plan: dict[str, Any], *, only: set[str] | None = None
) -> dict[str, dict[str, Any]]:
    """The rows of the planned runs of the sweep in ``root`` (those in ``only``, if given),
    by run id."""
    keys = plan["grid_keys"]
    return {
        r["id"]: run_row(r, root / "runs", keys)
        for r in plan["runs"]
        if only is None or r["id"] in only
    }


def ordered(rows: dict[str, dict[str, Any]], plan: dict[str, Any]) -> list[dict[str, Any]]:
    """The rows of every planned run, in grid order then seed."""
    order = {p: i for i, p in enumerate(dict.fromkeys(r["point"] for r in plan["runs"]))}
    runs = sorted(plan["runs"], key=lambda r: (order[r["point"]], r["seed"]))
    return [rows[r["id"]] for r in runs]


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list | dict):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def csv_text(rows: Sequence[dict[str, Any]], grid_keys: Sequence[str]) -> str:
    """``sweep.csv`` (module docstring)."""
    columns = ["id", *grid_keys, "seed", "status", "error"]
    columns += [m.name for m in METRICS] + _verdict_columns() + [m.name for m in TIMING]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def _stats(values: Sequence[tuple[float, int]]) -> dict[str, Any]:
    if not values:
        return {"n": 0}
    x = np.array([v for v, _ in values], dtype=float)
    seeds = [s for _, s in values]
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    return {
        "n": len(x),
        "median": float(med),
        "q1": float(q1),
        "q3": float(q3),
        "min": float(x.min()),
        "max": float(x.max()),
        "mean": float(x.mean()),
        "min_seed": seeds[int(np.argmin(x))],
        "max_seed": seeds[int(np.argmax(x))],
    }


def _number(v: Any) -> float | None:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, int | float) and math.isfinite(v):
        return float(v)
    return None


def summarize(rows: Sequence[dict[str, Any]], plan: dict[str, Any]) -> dict[str, Any]:
    """``summary.json`` without provenance (module docstring)."""
    keys = plan["grid_keys"]
    point_of = {r["id"]: r["point"] for r in plan["runs"]}
    counts = {s: 0 for s in ("complete", "failed", "interrupted", "pending")}
    points: dict[str, dict[str, Any]] = {}
    for r in rows:
        counts[r["status"]] += 1
        p = points.setdefault(
            point_of[r["id"]],
            {"grid": {k: r[k] for k in keys}, "rows": [], "failed_seeds": [], "pending_seeds": []},
        )
        if r["status"] == "complete":
            p["rows"].append(r)
        elif r["status"] == "failed":
            p["failed_seeds"].append(r["seed"])
        else:
            p["pending_seeds"].append(r["seed"])
    out_points = []
    for pid, p in points.items():
        metrics = {}
        for m in METRICS + TIMING:
            vals = [(x, r["seed"]) for r in p["rows"] if (x := _number(r[m.name])) is not None]
            metrics[m.name] = _stats(vals)
        out_points.append(
            {
                "id": pid,
                "grid": p["grid"],
                "count": len(p["rows"]),
                "failed_seeds": p["failed_seeds"],
                "unfinished_seeds": p["pending_seeds"],
                "verdict": {key: _verdict_count(p["rows"], key) for key in VERDICT_KEYS},
                "metrics": metrics,
            }
        )
    status = "complete"
    if counts["failed"]:
        status = "failed"
    if counts["interrupted"] or counts["pending"]:
        status = "incomplete"
    return {
        "status": status,
        "sweep": plan["sweep"],
        "runs": {"total": len(rows), **counts},
        "metrics": {m.name: m.description for m in METRICS + TIMING},
        "points": out_points,
    }


def _verdict_count(rows: Sequence[dict[str, Any]], key: str) -> dict[str, Any]:
    """How often guarantee ``key`` held over the complete runs of one grid point, and its worst
    run: one where it broke, by the most negative margin (coverage_converged: the lowest
    H/∫φ), else the smallest margin (coverage_converged: the longest convergence time)."""
    judged = [r for r in rows if r.get(f"holds_{key}") is not None]
    held = sum(1 for r in judged if r[f"holds_{key}"])
    worst = None
    if judged:

        def badness(r: dict[str, Any]) -> tuple[float, float, int]:
            margin = _number(r.get(f"margin_{key}"))
            if margin is None:  # coverage_converged: no margin
                if r[f"holds_{key}"]:
                    margin = -(_number(r.get(f"value_{key}")) or 0.0)
                else:
                    margin = _number(r.get("final_ratio")) or 0.0
            return (1.0 if r[f"holds_{key}"] else 0.0, margin, r["seed"])

        worst = min(judged, key=badness)
    return {
        "held": held,
        "judged": len(judged),
        "runs": len(rows),
        "k_of_n": f"{held}/{len(judged)}",
        "worst_id": None if worst is None else worst["id"],
        "worst_seed": None if worst is None else worst["seed"],
        "worst_holds": None if worst is None else worst[f"holds_{key}"],
        "worst_margin": None if worst is None else worst.get(f"margin_{key}"),
        "worst_value": None if worst is None else worst.get(f"value_{key}"),
    }


#: Relative distance to a bound within which a number is the bound (the verdict's tolerance).
_SAME = 1e-9


def format_number(v: float | None, spec: str, bound: float | None = None) -> str:
    """``v`` as ``spec``; near ``bound`` with as many more significant digits as it takes to
    tell the two apart (1.0000086 against a bound of 1 prints as 1.000009, not 1)."""
    if v is None:
        return "—"
    if spec == "d":
        return f"{v:.0f}" if float(v).is_integer() else f"{v:.3g}"
    text = format(v, spec)
    if bound is None or abs(v - bound) <= _SAME * abs(bound) or not spec.endswith("g"):
        return text  # within the verdict's tolerance of the bound: round-off, not a breach
    digits = int(spec[1:-1] or 6)
    while digits < 17 and format(v, f".{digits}g") == format(bound, f".{digits}g"):
        digits += 1
    return format(v, f".{digits}g")


_fmt = format_number


def markdown_table(summary: dict[str, Any], metrics: Sequence[str] = HEADLINE) -> str:
    """Markdown, one row per grid point: for each guarantee of the verdict in how many runs it
    held (``k/n``), then median [min–max] of ``metrics``; below, the worst run of each
    guarantee that broke somewhere (its id, value and margin)."""
    keys = list(summary["sweep"]["grid"])
    head = [*keys, "runs", *(_VERDICT_SHORT[k] for k in VERDICT_KEYS)]
    head += [_BY_NAME[m].description for m in metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    broken: list[str] = []
    for p in summary["points"]:
        cells = [_cell(p["grid"][k]) for k in keys]
        runs = str(p["count"])
        if p["failed_seeds"]:
            runs += f" (+{len(p['failed_seeds'])} failed)"
        cells.append(runs)
        for key in VERDICT_KEYS:
            v = p.get("verdict", {}).get(key) or {"k_of_n": "—", "held": 0, "judged": 0}
            cells.append(v["k_of_n"] if v["judged"] else "—")
            if v["judged"] and v["held"] < v["judged"]:
                where = ", ".join(_cell(p["grid"][k]) for k in keys)
                margin = v["worst_margin"]
                m = "—" if margin is None else _fmt(margin, ".3g")
                value = v["worst_value"]
                shown = "—" if value is None else _fmt(value, ".7g")
                broken.append(
                    f"| {where or 'all'} | {_VERDICT_SHORT[key]} | {v['k_of_n']} | "
                    f"`{v['worst_id']}` | {shown} | {m} |"
                )
        for name in metrics:
            metric = _BY_NAME[name]
            st, spec, bound = p["metrics"][name], metric.fmt, metric.bound
            if not st.get("n"):
                cells.append("—")
            elif st["n"] == 1 or st["min"] == st["max"]:
                cells.append(_fmt(st["median"], spec, bound))
            else:
                lo, hi = _fmt(st["min"], spec, bound), _fmt(st["max"], spec, bound)
                cells.append(f"{_fmt(st['median'], spec, bound)} [{lo}–{hi}]")
        lines.append("| " + " | ".join(cells) + " |")
    if broken:
        lines += ["", "| grid point | broken guarantee | held | worst run | value | margin |",
                  "|---|---|---|---|---|---|", *broken]  # fmt: skip
    return "\n".join(lines) + "\n"
