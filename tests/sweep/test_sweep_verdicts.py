"""Verdict counts of a sweep: k/n per guarantee and grid point, the worst run, digits near a
bound."""

from __future__ import annotations

import pytest

from covcomm.sweep.aggregate import VERDICT_KEYS, _fmt, _verdict_count, markdown_table


def _row(seed: int, **verdict: tuple[bool | None, float | None]) -> dict:
    row = {"id": f"p,seed={seed}", "seed": seed, "final_ratio": 0.9 + 0.01 * seed}
    for key in VERDICT_KEYS:
        holds, margin = verdict.get(key, (True, 1.0))
        row[f"holds_{key}"], row[f"margin_{key}"], row[f"value_{key}"] = holds, margin, margin
    return row


def test_counts_and_worst_run() -> None:
    rows = [
        _row(0, points_2rho_apart=(True, 1e-3)),
        _row(1, points_2rho_apart=(False, -2e-3)),
        _row(2, points_2rho_apart=(False, -5e-4)),
        _row(3, points_2rho_apart=(None, None)),  # not judged (e.g. one robot)
    ]
    v = _verdict_count(rows, "points_2rho_apart")
    assert (v["held"], v["judged"], v["runs"], v["k_of_n"]) == (1, 3, 4, "1/3")
    assert v["worst_id"] == "p,seed=1" and v["worst_margin"] == -2e-3
    held = _verdict_count(rows[:1] + [_row(5, points_2rho_apart=(True, 2e-4))], "points_2rho_apart")
    assert held["k_of_n"] == "2/2" and held["worst_seed"] == 5  # the smallest margin


def test_unconverged_worst_is_the_lowest_coverage() -> None:
    rows = [_row(s, coverage_converged=(False, None)) for s in (0, 1, 2)]
    v = _verdict_count(rows, "coverage_converged")
    assert v["k_of_n"] == "0/3" and v["worst_seed"] == 0  # final_ratio 0.90 is the lowest


@pytest.mark.parametrize(
    ("value", "text"),
    [(1.0000086, "1.00001"), (0.9999914, "0.99999"), (1.0, "1"), (1 + 1e-12, "1"),
     (0.9341, "0.9341"), (1.25, "1.25")],
)  # fmt: skip
def test_numbers_near_a_bound_keep_their_digits(value: float, text: str) -> None:
    assert _fmt(value, ".4g", 1.0) == text


def test_table_has_k_of_n_columns_and_the_worst_runs() -> None:
    rows = [_row(0), _row(1, speed_within_alpha=(False, -0.01))]
    for r in rows:
        r["status"] = "complete"
    summary = {
        "sweep": {"grid": {}},
        "points": [
            {
                "grid": {},
                "count": 2,
                "failed_seeds": [],
                "verdict": {k: _verdict_count(rows, k) for k in VERDICT_KEYS},
                "metrics": {},
            }
        ],
    }
    text = markdown_table(summary, metrics=())
    head, row = text.splitlines()[0], text.splitlines()[2]
    assert "| points 2ρ apart | speed ≤ α |" in head
    assert row == "| 2 | 2/2 | 2/2 | 1/2 | 2/2 | 2/2 |"
    assert "| all | speed ≤ α | 1/2 | `p,seed=1` | -0.01 | -0.01 |" in text
