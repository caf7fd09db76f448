"""The outputs reference cannot drift: docs/outputs.md is what the code declares, and real runs
write exactly the declared summary keys and timeseries arrays."""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from covcomm.outputs_doc import VERDICT_KEYS, outputs_markdown
from covcomm.run import run_scenario
from covcomm.scenario import apply_overrides, load_scenario
from covcomm.sinks.timeseries import CONSTANTS, DENSE_ROUTING_MAX, SERIES
from covcomm.summary import GUARANTEES, SUMMARY, Key

DOC = Path(__file__).resolve().parents[2] / "docs" / "outputs.md"


def test_docs_outputs_is_generated() -> None:
    assert DOC.read_text(encoding="utf-8") == outputs_markdown(), (
        "docs/outputs.md is stale: run python -m covcomm.outputs_doc --write docs/outputs.md"
    )


#: (world, extra overrides): the default controller in both worlds, and the message-passing
#: one with every optional summary section (lossy links, a silent robot, packet traffic).
RUNS = {
    "kinematic": ("kinematic", []),
    "mujoco": ("mujoco", []),
    "comms": (
        "kinematic",
        ["comms.loss=reliability", "faults.robot_failures=3:silent@0.2", "traffic.enabled=true"],
    ),
}


@pytest.fixture(scope="module", params=list(RUNS))
def run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    world, extra = RUNS[request.param]
    s = apply_overrides(load_scenario("guarded-fast"), ["trace.enabled=false", *extra])
    out = tmp_path_factory.mktemp(request.param) / "run"
    run_scenario(s, world=world, out_dir=out, duration_s=1.2, figures=False)
    return out


def _leaves(d: dict[str, Any], objects: set[str], prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        path = prefix + k
        nested = isinstance(v, dict) and v and path not in objects
        out += _leaves(v, objects, path + ".") if nested else [path]
    return out


def _written(k: Key, summary: dict[str, Any]) -> bool:
    if k.when == "world robotarium":
        return summary["world"] == "robotarium"
    return k.when == "always" or (
        "comms" in summary if k.when == "comms active" else "traffic" in summary
    )


def test_summary_has_exactly_the_documented_keys(run: Path) -> None:
    summary = json.loads((run / "summary.json").read_text())
    comms = run.parent.name.startswith("comms")
    assert ("comms" in summary) == ("traffic" in summary) == comms
    keys = [k for k in SUMMARY if _written(k, summary)]
    not_robotarium = [k for k in SUMMARY if k.when != "world robotarium"]
    assert len(keys) == len(not_robotarium) if comms else len(keys) < len(not_robotarium)
    leaves = _leaves(summary, {k.path for k in SUMMARY if k.type == "object"})
    patterns = [k.path for k in keys]
    matched = [[p for p in patterns if fnmatch.fnmatchcase(leaf, p)] for leaf in leaves]
    assert [leaf for leaf, m in zip(leaves, matched, strict=True) if len(m) != 1] == []
    assert {m[0] for m in matched} == set(patterns)  # nothing documented that is not written
    documented = list(dict.fromkeys(p.split(".")[0] for p in patterns))
    assert list(summary) == documented  # the file holds them in the documented order
    assert list(summary["verdict"]) == list(GUARANTEES)
    if comms:
        t = summary["traffic"]
        assert t["generated"] == t["delivered"] + t["queued"] + t["lost"] > 0
        assert summary["faults"]["robot_failures"][0]["robot"] == 3


def test_timeseries_has_exactly_the_declared_arrays(run: Path) -> None:
    summary = json.loads((run / "summary.json").read_text())
    bodies = summary["world"] == "mujoco"
    with np.load(run / "timeseries.npz") as z:
        arrays = {k: z[k] for k in z.files}
    n, k_ap, steps = 14, 2, summary["steps"]
    traffic = "traffic" in summary
    expected = {
        a.name: a
        for a in SERIES
        if a.when == "always"
        or (bodies and a.when == "rigid bodies")
        or (traffic and a.when == "traffic enabled")
    }
    assert 14 <= DENSE_ROUTING_MAX
    expected |= {a.name: a for a in CONSTANTS if a.when in ("always", f"N <= {DENSE_ROUTING_MAX}")}
    assert list(arrays) == list(expected)
    size = {"S": steps, "N": n, "K": k_ap, "N+K": n + k_ap}
    for name, a in expected.items():
        assert arrays[name].dtype == np.dtype(a.dtype), name
        assert arrays[name].shape == tuple(size.get(d, d) for d in a.shape), name


def test_the_verdict_table_names_the_five_keys_a_run_writes(run: Path) -> None:
    summary = json.loads((run / "summary.json").read_text())
    assert list(VERDICT_KEYS) == list(GUARANTEES) == list(summary["verdict"])
    assert list(GUARANTEES) == [
        "bodies_never_touch",
        "points_2rho_apart",
        "speed_within_alpha",
        "violation_bounded",
        "coverage_converged",
    ]
    text = DOC.read_text(encoding="utf-8")
    for key in GUARANTEES:
        assert f"| `{key}` | {GUARANTEES[key]} |" in text
