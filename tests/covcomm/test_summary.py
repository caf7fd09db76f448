"""The verdict on the paper's guarantees: yes/no and signed margins from a run's summary."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from covcomm.summary import GUARANTEES, summary_table, verdict

PHI, N, TWO_RHO, ALPHA = 0.644, 14, 0.16, 0.5
BOUND = 0.1 * PHI / N
REPO = Path(__file__).resolve().parents[2]


def _summary(**change: Any) -> dict[str, Any]:
    s = {
        "scenario": "x", "world": "mujoco", "status": "complete", "error": None,
        "steps": 1000, "sim_time_s": 10.0, "wall_time_s": 2.0, "real_time_factor": 5.0,
        "converged": True, "convergence_time_s": 3.5, "mean_stationary_fraction": 0.1,
        "coverage": {"final": 0.6, "phi_mass": PHI, "final_ratio": 0.6 / PHI},
        "communication": {"max_violation": 0.06, "max_violation_after_transient": 1e-3,
                          "transient_s": 1.0},
        "safety": {"contacts": {"robot_robot": 0, "robot_wall": 0, "robot_ap": 0},
                   "max_penetration_m": {"robot_robot": 0.0, "robot_wall": 0.0, "robot_ap": 0.0},
                   "min_body_gap_m": 0.04, "min_point_separation_m": 0.17, "two_rho_m": TWO_RHO,
                   "time_outside_safe_robot_s": 0.0},
        "speed": {"alpha_mps": ALPHA, "max_point_speed_mps": 0.49},
        "tracking": {"max_error_m": 0.009},
        "solver": {"qp_infeasible": 0, "qp_failures": 0, "robots_stuck_over_0p5s": 0,
                   "max_stuck_s": 0.0},
    }  # fmt: skip
    for path, value in change.items():
        *head, leaf = path.split("__")
        d = s
        for key in head:
            d = d[key]
        d[leaf] = value
    return s


def _verdict(s: dict[str, Any]) -> dict[str, Any]:
    return verdict(s, n_robots=N, violation_fraction=0.1)


def test_all_hold_with_their_margins() -> None:
    v = _verdict(_summary())
    assert list(v) == list(GUARANTEES)
    assert all(e["holds"] for e in v.values())
    assert v["bodies_never_touch"]["margin"] == 0.04
    assert v["points_2rho_apart"]["margin"] == pytest.approx(0.17 - TWO_RHO)
    assert v["speed_within_alpha"]["margin"] == pytest.approx(ALPHA - 0.49)
    assert v["violation_bounded"]["limit"] == pytest.approx(BOUND)
    assert v["violation_bounded"]["margin"] == pytest.approx(BOUND - 1e-3)
    assert v["coverage_converged"]["value"] == 3.5


def test_each_guarantee_breaks_alone() -> None:
    contact = _summary(safety__contacts={"robot_robot": 12, "robot_wall": 0, "robot_ap": 3},
                       safety__min_body_gap_m=-0.002)  # fmt: skip
    e = _verdict(contact)["bodies_never_touch"]
    assert e["holds"] is False and e["margin"] == -0.002 and "15 contact events" in e["says"]
    near = _verdict(_summary(safety__min_point_separation_m=0.873 * TWO_RHO))["points_2rho_apart"]
    assert near["holds"] is False and near["margin"] == pytest.approx(-0.127 * TWO_RHO)
    assert "0.873·2ρ" in near["says"]
    fast = _verdict(_summary(speed__max_point_speed_mps=1.06 * ALPHA))["speed_within_alpha"]
    assert fast["holds"] is False and fast["margin"] == pytest.approx(-0.06 * ALPHA)
    assert "1.060 α" in fast["says"]
    over = _summary(communication__max_violation_after_transient=BOUND * 1.001)
    assert _verdict(over)["violation_bounded"]["holds"] is False
    assert _verdict(_summary(communication__max_violation_after_transient=BOUND * 0.999))[
        "violation_bounded"
    ]["holds"]
    assert _verdict(_summary(converged=False))["coverage_converged"]["holds"] is False
    others = _verdict(contact)  # one broken guarantee leaves the others' verdicts alone
    assert all(e["holds"] for k, e in others.items() if k != "bodies_never_touch")


def test_a_step_that_could_not_be_scored_keeps_the_bound_from_holding() -> None:
    """A step after the transient whose c_i could not be computed (the routing reference
    failed: NaN) has an unknown violation; the bound is not said to hold over it, whatever
    the scored steps show. Before the transient, or in summaries without the key, it counts
    for nothing."""
    base = {"max_violation": 0.06, "max_violation_after_transient": 1e-3, "transient_s": 1.0}
    one = _summary(communication={**base, "unscored_steps": 1,
                                  "unscored_steps_after_transient": 1})  # fmt: skip
    e = _verdict(one)["violation_bounded"]
    assert e["holds"] is False and e["value"] == 1e-3
    assert e["says"].startswith("BROKEN: ") and "1 steps after 1 s could not be scored" in e["says"]
    early = _summary(communication={**base, "unscored_steps": 3,
                                    "unscored_steps_after_transient": 0})  # fmt: skip
    assert _verdict(early)["violation_bounded"]["holds"] is True
    assert _verdict(_summary())["violation_bounded"]["holds"] is True  # (no key: 0)


def test_the_limit_itself_holds() -> None:
    v = _verdict(_summary(speed__max_point_speed_mps=ALPHA, safety__min_point_separation_m=TWO_RHO))
    assert v["speed_within_alpha"]["holds"] and v["points_2rho_apart"]["holds"]


def test_nothing_to_judge_is_neither_yes_nor_no() -> None:
    s = _summary(steps=0, safety__min_body_gap_m=None, safety__min_point_separation_m=None,
                 speed__max_point_speed_mps=None,
                 communication__max_violation_after_transient=None)  # fmt: skip
    v = _verdict(s)
    assert [v[k]["holds"] for k in list(GUARANTEES)[:4]] == [None] * 4


def test_table_leads_with_the_verdict() -> None:
    s = _summary(safety__min_point_separation_m=0.873 * TWO_RHO)
    s = copy.deepcopy(s) | {"verdict": _verdict(s)}
    lines = summary_table(s).splitlines()
    (line,) = [x for x in lines if "points stay 2ρ apart" in x]
    assert line.split()[0] == "NO" and "0.873·2ρ" in line
    (conv,) = [x for x in lines if "coverage converged" in x]
    assert conv.split()[0] == "yes" and "converged at 3.50 s" in conv  # never "— s"


@pytest.mark.parametrize(
    ("whole", "after", "says"),
    [
        (0.06, 1e-3, "(whole run 0.06, in the first 1 s: routes start from λ = 0)"),
        (0.02, 0.02, "(whole run 0.02, after the 1 s transient)"),  # the worst came later
        (0.06, None, "(whole run 0.06, in the first 1 s: routes start from λ = 0)"),  # short run
    ],
)
def test_table_says_where_the_whole_runs_violation_was(
    whole: float, after: float | None, says: str
) -> None:
    s = _summary(
        communication__max_violation=whole, communication__max_violation_after_transient=after
    )
    (line,) = [x for x in summary_table(s).splitlines() if x.startswith("violation after")]
    assert line.endswith(says)


def test_paper_fast_in_mujoco_names_its_broken_separation(tmp_path: Path) -> None:
    """The faithful fast run loses the 2ρ separation of its points under dynamics."""
    out = tmp_path / "pf"
    proc = subprocess.run(
        [sys.executable, "-m", "covcomm", "run", "paper-fast", "--duration", "10", "--out",
         str(out), "--set", "trace.enabled=false"],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    (line,) = [x for x in proc.stdout.splitlines() if "points stay 2ρ apart" in x]
    assert line.split()[0] == "NO" and "BROKEN" in line
    v = json.loads((out / "summary.json").read_text())["verdict"]["points_2rho_apart"]
    assert v["holds"] is False and v["margin"] < 0


BROKEN = {
    "safety__contacts": {"robot_robot": 2, "robot_wall": 0, "robot_ap": 5},
    "safety__max_penetration_m": {"robot_robot": 1e-3, "robot_wall": 0.0, "robot_ap": 2.5e-3},
    "safety__min_body_gap_m": -0.0025,
    "safety__min_point_separation_m": 0.12,
    "safety__time_outside_safe_robot_s": 0.35,
    "speed__max_point_speed_mps": 0.55,
    "communication__max_violation_after_transient": 0.01,
    "converged": False,
    "convergence_time_s": None,
}


def _entries(v: dict[str, Any]) -> dict[str, tuple]:
    return {k: (e["holds"], e["value"], e["limit"], e["unit"], e["says"]) for k, e in v.items()}


def test_every_entry_in_full_when_all_hold() -> None:
    """Values, limits, units and sentences, worked by hand: 0.17/0.16 = 1.062, 0.49/0.5 = 0.98,
    bound 0.1 · 0.644/14 = 0.0046, 0.001 of the mean rate 0.046 = 2.2 %."""
    v = _verdict(_summary())
    assert _entries(v) == {
        "bodies_never_touch": (True, 0.04, 0.0, "m", "no contact; closest bodies 40.0 mm apart"),
        "points_2rho_apart": (
            True, 0.17, TWO_RHO, "m", "closest points 1.062·2ρ (170.0 mm ≥ 160 mm)"),
        "speed_within_alpha": (True, 0.49, ALPHA, "m/s", "fastest point 0.980 α"),
        "violation_bounded": (
            True, 1e-3, pytest.approx(BOUND), "—",
            "max violation after 1 s 0.001 = 2.2 % of the mean rate ∫φ/N (bound 10 %)"),
        "coverage_converged": (True, 3.5, None, "s", "converged at 3.50 s, H/∫φ = 0.9317"),
    }  # fmt: skip
    assert v["coverage_converged"]["margin"] is None


def test_every_entry_in_full_when_all_break() -> None:
    v = _verdict(_summary(**BROKEN))
    assert _entries(v) == {
        "bodies_never_touch": (
            False, -0.0025, 0.0, "m",
            "BROKEN: 7 contact events (robot–robot 2, robot–ap 5), deepest 2.5 mm"),
        "points_2rho_apart": (
            False, 0.12, TWO_RHO, "m",
            "BROKEN: closest points 0.750·2ρ (120.0 mm < 160 mm), 0.35 robot·s outside the "
            "safe cells"),
        "speed_within_alpha": (
            False, 0.55, ALPHA, "m/s", "BROKEN: fastest point 1.100 α (0.55 m/s > 0.5 m/s)"),
        "violation_bounded": (
            False, 0.01, pytest.approx(BOUND), "—",
            "BROKEN: max violation after 1 s 0.01 = 22 % of the mean rate ∫φ/N (bound 10 %)"),
        "coverage_converged": (False, None, None, "s", "not converged in 10 s, H/∫φ = 0.9317"),
    }  # fmt: skip
    assert v["bodies_never_touch"]["margin"] == -0.0025
    assert v["points_2rho_apart"]["margin"] == pytest.approx(-0.04)
    assert v["speed_within_alpha"]["margin"] == pytest.approx(-0.05)
    assert v["violation_bounded"]["margin"] == pytest.approx(BOUND - 0.01)


def test_every_entry_in_full_with_nothing_to_judge() -> None:
    v = _verdict(_summary(steps=0, **{
        "safety__min_body_gap_m": None, "safety__min_point_separation_m": None,
        "speed__max_point_speed_mps": None, "communication__max_violation_after_transient": None,
        "coverage__final_ratio": None, "converged": False, "convergence_time_s": None,
    }))  # fmt: skip
    assert _entries(v) == {
        "bodies_never_touch": (None, None, 0.0, "m", "no steps recorded"),
        "points_2rho_apart": (None, None, TWO_RHO, "m", "one robot: no pairs"),
        "speed_within_alpha": (None, None, ALPHA, "m/s", "no steps recorded"),
        "violation_bounded": (
            None, None, pytest.approx(BOUND), "—", "run not longer than the 1 s transient"),
        "coverage_converged": (False, None, None, "s", "not converged in 10 s, H/∫φ = —"),
    }  # fmt: skip
    assert all(e["margin"] is None for e in v.values())
    # Steps recorded but no gap measured (no bodies): still nothing to judge.
    assert _verdict(_summary(**{"safety__min_body_gap_m": None}))["bodies_never_touch"][
        "holds"] is None  # fmt: skip
    # One robot: the bound divides by N = 1, not 0.
    one = verdict(_summary(), n_robots=1, violation_fraction=0.1)["violation_bounded"]
    assert one["limit"] == pytest.approx(0.0644)


def test_strict_limits_at_equality() -> None:
    at = _verdict(_summary(**{"safety__min_point_separation_m": TWO_RHO,
                              "speed__max_point_speed_mps": ALPHA,
                              "communication__max_violation_after_transient": BOUND}))  # fmt: skip
    assert at["points_2rho_apart"]["holds"] and at["speed_within_alpha"]["holds"]
    assert at["violation_bounded"]["holds"]
    over = {
        "safety__min_point_separation_m": TWO_RHO * (1 - 2e-9),
        "speed__max_point_speed_mps": ALPHA * (1 + 2e-9),
        "communication__max_violation_after_transient": BOUND * (1 + 1e-12),
    }
    v = _verdict(_summary(**over))
    keys = ("points_2rho_apart", "speed_within_alpha", "violation_bounded")
    assert not any(v[k]["holds"] for k in keys)


TABLE = """x / mujoco  (INTERRUPTED)

  NO   bodies never touch                      BROKEN: 7 contact events (robot–robot 2, robot–ap 5), deepest 2.5 mm
  NO   points stay 2ρ apart                    BROKEN: closest points 0.750·2ρ (120.0 mm < 160 mm), 0.35 robot·s outside the safe cells
  NO   speed ≤ α                               BROKEN: fastest point 1.100 α (0.55 m/s > 0.5 m/s)
  NO   violation bounded after the transient   BROKEN: max violation after 1 s 0.01 = 22 % of the mean rate ∫φ/N (bound 10 %)
  NO   coverage converged                      not converged in 10 s, H/∫φ = 0.9317

simulated / wall              10.00 s / 2.00 s  (5.0× real time)
H final / ∫φ                  0.6 / 0.644 = 0.9317
violation after transient     0.01  (whole run 0.06, in the first 1 s: routes start from λ = 0)
contacts r-r / r-wall / r-AP  2 / 0 / 5
min body gap                  -2.5 mm
min separation / 2ρ           0.12 / 0.16 m
outside safe cells            0.35 robot·s
max point speed / α           0.55 / 0.5 m/s
max tracking error            9.00 mm
stationary (mean)             0.100
QP infeasible / failed        3 / 1
robots stuck > 0.5 s          1 (longest 0.75 s)"""  # noqa: E501


def test_table_in_full() -> None:
    s = _summary(status="interrupted", error="interrupted", **BROKEN, **{
        "solver__qp_infeasible": 3, "solver__qp_failures": 1,
        "solver__robots_stuck_over_0p5s": 1, "solver__max_stuck_s": 0.75})  # fmt: skip
    assert summary_table({**s, "verdict": _verdict(s)}) == TABLE
    failed = _summary(status="failed", error="world: MuJoCo warning")
    head = summary_table({**failed, "verdict": _verdict(failed)}).splitlines()[0]
    assert head == "x / mujoco  (FAILED: world: MuJoCo warning)"
    empty = _summary(**{"safety__min_body_gap_m": None, "real_time_factor": None})
    lines = summary_table(empty).splitlines()  # no verdict yet: the figures alone
    assert lines[3].startswith("simulated / wall") and "(—× real time)" in lines[3]
    assert "min body gap                  —" in lines


TABLE_LARGE = """x / mujoco

  yes  bodies never touch                      no contact; closest bodies 500.0 mm apart
  yes  points stay 2ρ apart                    closest points 1.200·2ρ (1200.0 mm ≥ 1000 mm)
  yes  speed ≤ α                               fastest point 0.980 α
  yes  violation bounded after the transient   max violation after 1 s 0.0123 = 1.9 % of the mean rate ∫φ/N (bound 95 %)
  yes  coverage converged                      converged at 3.50 s, H/∫φ = 0.9500

simulated / wall              10.00 s / 2.00 s  (12.3× real time)
H final / ∫φ                  0.6 / 0.644 = 0.9500
violation after transient     0.0123  (whole run 0.06, in the first 1 s: routes start from λ = 0)
contacts r-r / r-wall / r-AP  0 / 0 / 0
min body gap                  500.0 mm
min separation / 2ρ           1.2 / 1 m
outside safe cells            0 robot·s
max point speed / α           0.49 / 0.5 m/s
max tracking error            12.35 mm
stationary (mean)             0.100
QP infeasible / failed        0 / 0
robots stuck > 0.5 s          0 (longest 0.00 s)"""  # noqa: E501

TABLE_ONE_STEP = """x / mujoco

  NO   bodies never touch                      BROKEN: 3 contact events (robot–wall 3), deepest 500.0 mm
  NO   points stay 2ρ apart                    BROKEN: closest points 0.500·2ρ (500.0 mm < 1000 mm), 1 robot·s outside the safe cells
   ?   speed ≤ α                               no steps recorded"""  # noqa: E501


def test_tables_with_large_numbers_one_robot_and_one_step() -> None:
    """Millimetres of half a metre, 2ρ = 1 m, one robot (the mean rate ∫φ/1: 0.012345/0.644 =
    1.9 %), a summary without a status (complete), and a one-step run (judged, not empty)."""
    s = _summary(**{
        "safety__min_body_gap_m": 0.5, "safety__min_point_separation_m": 1.2,
        "safety__two_rho_m": 1.0, "coverage__final_ratio": 0.95,
        "communication__max_violation_after_transient": 0.012345,
        "tracking__max_error_m": 0.0123456, "real_time_factor": 12.345,
    })  # fmt: skip
    s.pop("status")
    v = verdict(s, n_robots=1, violation_fraction=0.95)
    assert summary_table({**s, "verdict": v}) == TABLE_LARGE
    one = _summary(steps=1, **{
        "safety__contacts": {"robot_robot": 0, "robot_wall": 3, "robot_ap": 0},
        "safety__max_penetration_m": {"robot_robot": 0.0, "robot_wall": 0.5, "robot_ap": 0.0},
        "speed__max_point_speed_mps": None, "safety__min_point_separation_m": 0.5,
        "safety__two_rho_m": 1.0, "safety__time_outside_safe_robot_s": 1.0,
    })  # fmt: skip
    table = summary_table({**one, "verdict": _verdict(one)})
    assert table.startswith(TABLE_ONE_STEP + "\n")
