"""benchmarks/robust_verdict.py re-measures one controller beside an earlier result's others."""

from __future__ import annotations

import importlib.util
import json
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benchmarks" / "robust_verdict.py"


def _module():
    sys.path.insert(0, str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("robust_verdict", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write_run(
    folder: Path, controller: str, seed: int, *, ratio: float = 0.95, broken: tuple[str, ...] = ()
) -> None:
    """A complete run directory of ``controller`` under ``folder/runs``, every guarantee held
    except ``broken``."""
    rv = _module()
    run = folder / "runs" / f"controller={controller},seed={seed}"
    run.mkdir(parents=True)
    verdict = {k: {"holds": k not in broken, "value": 0.0} for k, _ in rv.GUARANTEES}
    summary = {
        "status": "complete",
        "verdict": verdict,
        "coverage": {"final_ratio": ratio},
        "convergence_time_s": 4.0,
        "speed": {"max_point_speed_mps": 0.4, "alpha_mps": 0.5},
    }
    (run / "summary.json").write_text(json.dumps(summary))
    (run / "scenario.toml").write_text(f'controller = "{controller}"\nseed = {seed}\n')


def test_only_controllers_cuts_the_grid_and_keeps_the_rest(tmp_path: Path) -> None:
    rv = _module()
    for stem in rv.CONDITIONS:
        src = rv.sweep_file(stem)
        cut = rv.only_controllers(src, tmp_path, ("robust",))
        before, after = tomllib.loads(src.read_text()), tomllib.loads(cut.read_text())
        assert after["grid"]["controller"] == ["robust"]
        if before["scenario"].endswith(".toml"):  # a file beside the sweep: the same file
            assert Path(after["scenario"]) == (src.parent / before["scenario"]).resolve()
            assert Path(after["scenario"]).is_file()
            before["scenario"] = after["scenario"]
        assert {k: v for k, v in after.items() if k != "grid"} == {
            k: v for k, v in before.items() if k != "grid"
        }


def test_only_controllers_refuses_a_file_without_a_controller_grid(tmp_path: Path) -> None:
    rv = _module()
    bad = tmp_path / "bad.toml"
    bad.write_text('scenario = "paper-fast"\nseeds = 2\n')
    with pytest.raises(SystemExit, match="no single controller"):
        rv.only_controllers(bad, tmp_path / "out", ("robust",))


def test_collect_takes_the_other_controllers_from_the_previous_result(tmp_path: Path) -> None:
    rv = _module()
    _write_run(tmp_path / "fast-ideal", "robust", 0)
    old = {"fast-ideal": {c: [{"id": f"old-{c}"}] for c in rv.CONTROLLERS}}
    rows = rv.collect(tmp_path, old, ("robust",))
    assert [r["id"] for r in rows["fast-ideal"]["robust"]] == ["controller=robust,seed=0"]
    assert rows["fast-ideal"]["paper"] == [{"id": "old-paper"}]
    assert rows["fast-ideal"]["guarded"] == [{"id": "old-guarded"}]
    assert rows["slow-ideal"]["robust"] == []  # not measured, and not taken from the old


def test_collect_prefers_found_runs_of_the_other_controllers(tmp_path: Path) -> None:
    """A condition re-run for every controller reads all of them from the runs, none old."""
    rv = _module()
    for c in rv.CONTROLLERS:
        _write_run(tmp_path / "slow-ideal", c, 0)
    old = {s: {c: [{"id": f"old-{c}"}] for c in rv.CONTROLLERS} for s in rv.CONDITIONS}
    rows = rv.collect(tmp_path, old, ("robust",))
    for c in rv.CONTROLLERS:
        assert [r["id"] for r in rows["slow-ideal"][c]] == [f"controller={c},seed=0"]
    assert rows["fast-ideal"]["guarded"] == [{"id": "old-guarded"}]
    assert rows["fast-ideal"]["robust"] == []


def test_families_table_sets_robust_beside_guarded(tmp_path: Path) -> None:
    rv = _module()
    _write_run(tmp_path / "family-teams", "robust", 0, ratio=0.95, broken=("violation_bounded",))
    _write_run(tmp_path / "family-teams", "robust", 1, ratio=0.952)
    guarded = {
        "runs": 10,
        "verdict": {k: {"k_of_n": "7/10"} for k, _ in rv.GUARANTEES},
        "final_ratio": {"median": 0.951},
    }
    gen = tmp_path / "generalisation.json"
    gen.write_text(json.dumps({"families": {"teams": {"guarded": guarded}}}))
    text, runs = rv.families_table(tmp_path, gen)
    lines = text.splitlines()
    assert (
        lines[2]
        == "| teams | guarded | 10 | 7/10 | 7/10 | 7/10 | 7/10 | 7/10 | — | 0.9510 | 1.0000 |"
    )
    assert lines[3] == "|  | robust | 2 | 2/2 | 2/2 | 2/2 | 1/2 | 2/2 | 1/2 | 0.9510 | 1.0000 |"
    assert len(lines) == 4 and len(runs["teams"]) == 2 and runs["sparse"] == []
