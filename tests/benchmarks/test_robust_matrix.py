"""benchmarks/robust_matrix.py: the families × conditions cells, their sweep files and table."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

from covcomm.sweep.spec import parse_sweep

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benchmarks" / "robust_matrix.py"


def _module():
    sys.path.insert(0, str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("robust_matrix", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write_run(folder: Path, controller: str, seed: int, ratio: float, broken=()) -> None:
    rm = _module()
    run = folder / "runs" / f"controller={controller},seed={seed}"
    run.mkdir(parents=True)
    verdict = {k: {"holds": k not in broken, "value": 0.0} for k, _ in rm.GUARANTEES}
    summary = {
        "status": "complete",
        "verdict": verdict,
        "coverage": {"final_ratio": ratio},
        "convergence_time_s": None,
        "speed": {"max_point_speed_mps": 0.4, "alpha_mps": 0.5},
    }
    (run / "summary.json").write_text(json.dumps(summary))
    (run / "scenario.toml").write_text(f'controller = "{controller}"\nseed = {seed}\n')


def test_every_cell_is_a_valid_sweep_of_the_family_with_the_condition_set() -> None:
    rm = _module()
    for condition, (_, keys, _) in rm.CONDITIONS.items():
        text = rm.sweep_text("sparse", condition, ("robust", "guarded"), 2)
        sweep = parse_sweep(text)
        assert len(sweep.runs) == 4  # two controllers × two seeds
        for run in sweep.runs:
            sc = run.scenario
            assert sc.run.duration_s == 20.0 and sc.trace.enabled is False
            for key, value in keys.items():
                section, name = key.split(".")
                assert getattr(getattr(sc, section), name) == value, (condition, key)


def test_table_counts_each_cell_and_compares_with_guarded(tmp_path: Path) -> None:
    rm = _module()
    cell = tmp_path / "teams-friction"
    _write_run(cell, "robust", 0, 0.95, broken=("violation_bounded",))
    _write_run(cell, "robust", 1, 0.96)
    _write_run(cell, "guarded", 0, 0.95)
    cells = rm.collect(tmp_path, ("teams",), None)
    lines = rm.table(cells).splitlines()
    assert lines[2] == (
        "| teams | μ = 0.4 | guarded | 1 | 1/1 | 1/1 | 1/1 | 1/1 | 1/1 | 1/1 | 0.9500 | 1.0000 |"
    )
    assert lines[3] == (
        "|  |  | robust | 2 | 2/2 | 2/2 | 2/2 | 1/2 | 2/2 | 1/2 | 0.9550 | 1.0053 |"
    )
    assert len(lines) == 4
    totals = rm.totals(cells)
    assert totals["robust"]["runs"] == 2 and totals["robust"]["violation_bounded"] == 1
    assert totals["robust"]["all_five"] == 1


def test_previous_result_fills_cells_without_runs(tmp_path: Path) -> None:
    rm = _module()
    cell = tmp_path / "paper-loss-reliability"
    _write_run(cell, "robust", 0, 0.95)
    old = {"paper": {"epuck": {"robust": [{"holds": {}, "final_ratio": 0.9}]}}}
    cells = rm.collect(tmp_path, ("paper",), old)
    assert len(cells["paper"]["loss-reliability"]["robust"]) == 1
    assert cells["paper"]["epuck"]["robust"] == old["paper"]["epuck"]["robust"]
    assert cells["paper"]["ideal"]["robust"] == []
    # a condition without a target is marked, and its runs do not count in the totals
    assert "loss 1 − R(d) ¹" in rm.table(
        {"paper": {"loss-reliability": cells["paper"]["loss-reliability"]}}
    )
    assert rm.totals({"paper": {"loss-reliability": cells["paper"]["loss-reliability"]}}) == {}
