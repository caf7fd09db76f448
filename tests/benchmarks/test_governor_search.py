"""benchmarks/governor_search.py: its sequences, one small search and its table."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benchmarks" / "governor_search.py"


def _module():
    sys.path.insert(0, str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("governor_search", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_sequence_kinds_turn_as_described() -> None:
    gs = _module()
    rng = np.random.default_rng(0)
    walk = np.abs(np.diff(gs.directions("walk", rng, 400), axis=0))
    # 5–30° a period, Gaussian: no step of a walk is a jump of several times its scale.
    assert np.degrees(np.median(walk)) > 2.0 and np.degrees(walk.max()) < 6 * 30
    jumps = np.diff(gs.directions("jumps", rng, 400), axis=0)
    held = np.mean(jumps == 0.0)
    assert 0.7 < held < 0.95  # a jump with probability 0.05–0.3 a period
    assert np.abs(jumps).max() <= np.pi


def test_a_small_search_reports_every_kind_against_alpha() -> None:
    """14 sequences of the paper's robot: the planning speed is α / (1 + κ), and every
    sequence's largest point speed lies between a quarter of the plan and 1.1 α."""
    gs = _module()
    r = gs.search("ideal", 14, 0)
    assert r["sequences"] == 14 and 0.05 < r["kappa"] < 0.5
    assert r["plan_over_alpha"] == 1.0 / (1.0 + r["kappa"])
    assert 0.25 * r["plan_over_alpha"] < r["p99_over_alpha"] <= r["max_over_alpha"] < 1.1
    assert set(r["by_kind"]) == {"walk"}  # one batch of N = 14: the first kind
    row = gs.table({"ideal": r}).splitlines()[2]
    assert row.startswith("| paper-fast, ideal | ") and row.endswith(" / — / — |")
