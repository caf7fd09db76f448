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
