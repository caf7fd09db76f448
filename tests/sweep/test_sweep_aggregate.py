"""Tests for covcomm.sweep.aggregate: per-point statistics on five and four seeds whose
median, quartiles, extremes and their seeds are known, what counts (complete runs, numbers
only), the run counts and status, the table and CSV cells, and the rows read from run
directories."""

import csv
import io
import json

import pytest

from covcomm.sweep.aggregate import (
    METRICS,
    TIMING,
    collect,
    csv_text,
    markdown_table,
    ordered,
    summarize,
)

KEY = "motion.speed_mps"


def row(rid: str, seed: int, status: str = "complete", **metrics: object) -> dict:
    r = {"id": rid, KEY: float(rid.split("-")[0]), "seed": seed, "status": status, "error": None}
    r.update({m.name: None for m in METRICS + TIMING})
    r.update(metrics)
    return r


# Point 0.1: five complete seeds (10..14), one failed (15), one pending (16).
FINAL = [0.9, 0.7, 0.95, 0.8, 0.85]  # sorted 0.7 0.8 0.85 0.9 0.95
CONTACTS = [0, 3, 1, 0, 2]
ROWS = [
    row(
        f"0.1-s{10 + i}",
        10 + i,
        final_ratio=f,
        contacts=c,
        converged=bool(i % 2),
        first_feasible_s=None if i == 4 else 0.1 * (i + 1),
        max_tracking_error_m=float("nan") if i == 0 else 1e-3 * i,
    )
    for i, (f, c) in enumerate(zip(FINAL, CONTACTS, strict=True))
]
ROWS += [row("0.1-s15", 15, "failed", final_ratio=0.0), row("0.1-s16", 16, "pending")]
# Point 0.5: four seeds, values 1, 2, 3, 10 (seed 3 → 10, 1 → 1, 2 → 2, 0 → 3).
SEEDS_05 = {3: 10, 1: 1, 2: 2, 0: 3}
ROWS += [row(f"0.5-s{s}", s, final_ratio=v) for s, v in SEEDS_05.items()]
PLAN = {
    "grid_keys": [KEY],
    "sweep": {"scenario": "paper-slow", "grid": {KEY: [0.1, 0.5]}},
    "runs": [{"id": r["id"], "point": r["id"].split("-")[0], "seed": r["seed"]} for r in ROWS],
}


def point(summary: dict, pid: str) -> dict:
    return next(p for p in summary["points"] if p["id"] == pid)


def test_five_seeds_known_median_quartiles_extremes_and_their_seeds() -> None:
    st = point(summarize(ROWS, PLAN), "0.1")["metrics"]["final_ratio"]
    assert st["n"] == 5  # the failed run's 0.0 does not count
    assert st["median"] == pytest.approx(0.85)
    assert st["q1"] == pytest.approx(0.8) and st["q3"] == pytest.approx(0.9)
    assert (st["min"], st["max"]) == (0.7, 0.95)
    assert st["mean"] == pytest.approx(0.84)
    assert (st["min_seed"], st["max_seed"]) == (11, 12)


def test_four_seeds_interpolate_the_quartiles() -> None:
    """1, 2, 3, 10: median 2.5 (not the mean 4), q1 = 1.75, q3 = 4.75 (linear)."""
    st = point(summarize(ROWS, PLAN), "0.5")["metrics"]["final_ratio"]
    assert (st["n"], st["median"], st["q1"], st["q3"]) == (4, 2.5, 1.75, 4.75)
    assert (st["min"], st["max"], st["mean"]) == (1.0, 10.0, 4.0)
    assert (st["min_seed"], st["max_seed"]) == (1, 3)


def test_ties_and_missing_values() -> None:
    p = point(summarize(ROWS, PLAN), "0.1")["metrics"]
    # Contacts 0, 3, 1, 0, 2: the first seed of the minimum (10), the maximum's (11).
    assert (p["contacts"]["min_seed"], p["contacts"]["max_seed"]) == (10, 11)
    assert p["contacts"]["median"] == 1.0
    # Booleans count as 0/1: two of five converged.
    assert p["converged"]["mean"] == pytest.approx(0.4) and p["converged"]["n"] == 5
    # None and NaN are not counted.
    assert p["first_feasible_s"]["n"] == 4 and p["first_feasible_s"]["max"] == pytest.approx(0.4)
    assert p["max_tracking_error_m"]["n"] == 4 and p["max_tracking_error_m"]["min_seed"] == 11
    assert p["delivered_fraction"] == {"n": 0}


def test_counts_and_status() -> None:
    s = summarize(ROWS, PLAN)
    assert s["runs"] == {"total": 11, "complete": 9, "failed": 1, "interrupted": 0, "pending": 1}
    assert s["status"] == "incomplete"
    p = point(s, "0.1")
    assert (p["count"], p["failed_seeds"], p["unfinished_seeds"]) == (5, [15], [16])
    assert p["grid"] == {KEY: 0.1}
    done = [r for r in ROWS if r["status"] != "pending"]
    assert summarize(done, PLAN)["status"] == "failed"
    ok = [r for r in ROWS if r["status"] == "complete"]
    assert summarize(ok, PLAN)["status"] == "complete"
    assert set(s["metrics"]) == {m.name for m in METRICS + TIMING}


def test_table_shows_median_and_range() -> None:
    table = markdown_table(summarize(ROWS, PLAN), ["final_ratio", "contacts", "converged"])
    lines = table.splitlines()
    # the verdict's k/n columns first (these rows carry no verdict: —), then the metrics
    assert lines[0] == "| motion.speed_mps | runs | bodies apart | points 2ρ apart | " \
        "speed ≤ α | violation bounded | converged | H final / ∫φ | " \
        "contact events, all kinds | converged (strict criterion) |"  # fmt: skip
    no_verdict = "— | — | — | — | —"
    assert (
        lines[2] == f"| 0.1 | 5 (+1 failed) | {no_verdict} | 0.85 [0.7–0.95] | 1 [0–3] | 0 [0–1] |"
    )
    assert lines[3] == f"| 0.5 | 4 | {no_verdict} | 2.5 [1–10] | — | — |"


def test_csv_cells_are_exact() -> None:
    text = csv_text(ROWS[:2], [KEY])
    rows = list(csv.DictReader(io.StringIO(text)))
    assert rows[0]["final_ratio"] == "0.9" and rows[0]["converged"] == "false"
    assert rows[1]["converged"] == "true" and rows[0]["delivered_fraction"] == ""
    assert rows[1]["first_feasible_s"] == repr(0.1 * 2)
    assert list(rows[0])[:5] == ["id", KEY, "seed", "status", "error"]


def write_run(root, rid: str, summary: dict | None = None, failure: dict | None = None) -> None:
    d = root / "runs" / rid
    d.mkdir(parents=True)
    if summary is not None:
        (d / "summary.json").write_text(json.dumps(summary))
    if failure is not None:
        (d / "failure.json").write_text(json.dumps(failure))


RUN_SUMMARY = {
    "status": "complete",
    "converged": True,
    "convergence_time_s": 2.5,
    "coverage": {"final_ratio": 0.93},
    "safety": {
        "contacts": {"robot_robot": 1, "robot_wall": 2, "robot_ap": 4},
        "min_point_separation_m": 0.18,
        "two_rho_m": 0.16,
        "min_body_gap_m": 0.01,
    },
    "speed": {"max_point_speed_mps": 0.55, "max_body_speed_mps": 0.45, "alpha_mps": 0.5},
    "tracking": {"max_error_m": 0.004},
    "communication": {"max_violation": 0.2, "first_feasible_s": 0.3},
    "solver": {"qp_infeasible": 7},
    "wall_time_s": 1.5,
}


def test_rows_are_read_from_the_run_directories(tmp_path) -> None:
    """run_row reads each metric from summary.json (ratios over 2ρ and α, contacts summed, a
    missing key empty), the status from the directory (failed: failure.json's error), and
    ordered() puts the rows in grid order then seed."""
    plan = {
        "grid_keys": [KEY],
        "runs": [
            {"id": "b1", "point": "0.5", "seed": 1, "grid": {KEY: 0.5}},
            {"id": "a1", "point": "0.1", "seed": 1, "grid": {KEY: 0.1}},
            {"id": "a0", "point": "0.1", "seed": 0, "grid": {KEY: 0.1}},
            {"id": "b0", "point": "0.5", "seed": 0, "grid": {KEY: 0.5}},
            {"id": "c0", "point": "0.9", "seed": 0, "grid": {KEY: 0.9}},
            {"id": "d0", "point": "0.9", "seed": 1, "grid": {KEY: 0.9}},
        ],
    }
    write_run(tmp_path, "a0", RUN_SUMMARY)
    write_run(tmp_path, "a1", {**RUN_SUMMARY, "status": "interrupted"})
    write_run(tmp_path, "b1", RUN_SUMMARY, failure={"error": "world: boom"})
    write_run(tmp_path, "c0", {"status": "failed", "error": "run: bad"}, failure={})
    rows = collect(tmp_path, plan)
    a0 = rows["a0"]
    assert (a0["id"], a0[KEY], a0["seed"], a0["status"], a0["error"]) == (
        "a0", 0.1, 0, "complete", None)  # fmt: skip
    assert a0["final_ratio"] == 0.93 and a0["converged"] is True
    assert a0["convergence_time_s"] == 2.5 and a0["contacts"] == 7
    assert a0["contacts_robot_robot"] == 1 and a0["contacts_robot_wall"] == 2
    assert a0["contacts_robot_ap"] == 4
    assert a0["min_separation_over_2rho"] == pytest.approx(0.18 / 0.16)
    assert a0["max_point_speed_over_alpha"] == pytest.approx(1.1)
    assert a0["max_body_speed_over_alpha"] == pytest.approx(0.9)
    assert a0["min_body_gap_m"] == 0.01 and a0["max_tracking_error_m"] == 0.004
    assert a0["max_violation"] == 0.2 and a0["first_feasible_s"] == 0.3
    assert a0["qp_infeasible"] == 7 and a0["wall_time_s"] == 1.5
    assert a0["qp_failures"] is None and a0["delivered_fraction"] is None
    assert a0["real_time_factor"] is None
    assert (rows["a1"]["status"], rows["a1"]["error"]) == ("interrupted", "interrupted")
    assert rows["a1"]["final_ratio"] is None  # only complete runs are read
    assert (rows["b1"]["status"], rows["b1"]["error"]) == ("failed", "world: boom")
    assert (rows["c0"]["status"], rows["c0"]["error"]) == ("failed", "run: bad")
    assert (rows["d0"]["status"], rows["d0"]["error"]) == ("pending", None)
    assert rows["b0"]["status"] == "pending"
    (tmp_path / "runs" / "d0").mkdir()
    (tmp_path / "runs" / "d0" / "failure.json").write_text("not json")
    assert collect(tmp_path, plan, only={"d0"})["d0"]["error"] == "failed"
    assert set(collect(tmp_path, plan, only={"a0", "b0"})) == {"a0", "b0"}
    order = [r["id"] for r in ordered(rows, plan)]
    assert order == ["b0", "b1", "a0", "a1", "c0", "d0"]


def test_ratios_and_sums_of_incomplete_summaries() -> None:
    by = {m.name: m for m in METRICS}
    partial = {"safety": {"contacts": "n/a", "min_point_separation_m": 0.1, "two_rho_m": 0.0}}
    assert by["contacts"].read(partial) is None
    assert by["min_separation_over_2rho"].read(partial) is None  # 2ρ = 0: no ratio
    assert by["max_point_speed_over_alpha"].read({"speed": {"alpha_mps": 0.5}}) is None
    assert by["final_ratio"].read({"coverage": 0.9}) is None  # not a table
    assert by["contacts"].read({"safety": {"contacts": {"a": "2", "b": 3}}}) == 5


def test_traffic_rates_are_per_robot_per_simulated_second() -> None:
    """1200 packets sensed and 900 delivered by 3 robots in 2 s: 200 and 150 per robot and
    second; none without traffic, without the per-robot list or without simulated time."""
    by = {m.name: m for m in METRICS}
    tr = {"generated": 1200, "delivered": 900, "robot_max_queue": [4, 0, 7]}
    s = {"sim_time_s": 2.0, "traffic": tr}
    assert by["generated_hz_per_robot"].read(s) == 200.0
    assert by["delivered_hz_per_robot"].read(s) == 150.0
    assert by["delivered_hz_per_robot"].read({"sim_time_s": 2.0}) is None
    assert by["delivered_hz_per_robot"].read({**s, "sim_time_s": 0.0}) is None
    bare = {"sim_time_s": 2.0, "traffic": {**tr, "robot_max_queue": []}}
    assert by["generated_hz_per_robot"].read(bare) is None


def test_list_cells_table_rule_and_single_runs() -> None:
    """A list-valued grid key is written as compact JSON; lines end in \\n; the table's rule
    has one |---| per column; a point with one run (or all runs equal) shows the value alone,
    counts without decimals, a missing metric as —."""
    key = "access_points.positions"
    rows = [
        {**row("0.1-s0", 0, final_ratio=0.9, contacts=2, converged=True), key: [[0.5, 1]]},
        {**row("0.5-s0", 0, final_ratio=0.8, contacts=1.5), key: [[1, 1]]},
        {**row("0.5-s1", 1, final_ratio=0.8, contacts=1.5), key: [[1, 1]]},
    ]
    text = csv_text(rows, [key])
    assert "\r" not in text and text.endswith("\n")
    assert next(csv.DictReader(io.StringIO(text)))[key] == "[[0.5,1]]"
    plan = {
        "grid_keys": [key],
        "sweep": {"grid": {key: [[[0.5, 1]], [[1, 1]]]}},
        "runs": [{"id": r["id"], "point": r["id"].split("-")[0], "seed": r["seed"]} for r in rows],
    }
    lines = markdown_table(summarize(rows, plan), ["final_ratio", "contacts", "qp_failures"])
    lines = lines.splitlines()
    assert lines[1] == "|---" * 10 + "|"  # point, runs, five verdict keys, three metrics
    assert lines[2] == "| [[0.5,1]] | 1 | — | — | — | — | — | 0.9 | 2 | — |"
    assert lines[3] == "| [[1,1]] | 2 | — | — | — | — | — | 0.8 | 1.5 | — |"
