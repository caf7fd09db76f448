"""The Robotarium export: the mapping is a similarity (rates and constraints unchanged), the
margins are what the collision rules need, refusals are one line, imports are rewritten, and
the exported paper-slow and guarded-slow submissions run to completion in the Robotarium's own
simulator (the PyPI release) with no error it reports.

Each submission runs in a process of its own: the PyPI release keeps its error counters in a
mutable default argument (``_validate(self, errors={})``), shared by every instance of one
process, so a second simulator in the same process would inherit the first one's errors.
"""

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from covcomm.channel import links
from covcomm.cli import main
from covcomm.coverage import evaluate
from covcomm.export.robotarium import (
    ALGORITHM_MODULES,
    map_scenario,
    needed_safety_margin_m,
    rewrite_imports,
)
from covcomm.geometry import voronoi
from covcomm.routing import solve_reference
from covcomm.scenario import ScenarioError, apply_overrides, load_scenario

SHORT = ["--set", "run.duration_s=1"]


def test_needed_margin_from_the_rules() -> None:
    # the older release: centres 0.11 apart, d = 0.05 on both, 5 mm slack
    assert needed_safety_margin_m(0.05, 0.055) == pytest.approx(0.055 + 0.05 + 0.005)
    # V2 alone would need 0.0675 + 0.025 + 0.005 with d = 0.05
    assert needed_safety_margin_m(0.025, 0.01) == pytest.approx(0.055 + 0.025 + 0.005)


def test_mapping_is_a_similarity_of_the_problem() -> None:
    # A 4 x 2 arena maps with scale 0.8 onto the Robotarium's 3.2 x 2.
    src = apply_overrides(
        load_scenario("paper-slow"),
        ["arena.vertices=[[0,0],[4,0],[4,2],[0,2]]", "access_points.positions=[[1.5,1],[2.5,1]]",
         "density.means=[[4,2],[0.1,0.1]]", "robots.ring_radius_m=0.35"],
    )  # fmt: skip
    mapped, how = map_scenario(src)
    assert how.scale == pytest.approx(0.8) and how.offset_m == pytest.approx((-1.6, -0.8))
    x_new = mapped.initial_positions()
    x_src = (x_new - np.array(how.offset_m)) / how.scale
    cov_src = evaluate(voronoi(x_src, src.arena()), src.density(), src.sensing())
    cov_new = evaluate(voronoi(x_new, mapped.arena()), mapped.density(), mapped.sensing())
    np.testing.assert_allclose(cov_new.rates, cov_src.rates, rtol=1e-9)
    ref_src = solve_reference(links(x_src, src.access_points(), src.channel()), cov_src.rates)
    ref_new = solve_reference(links(x_new, mapped.access_points(), mapped.channel()), cov_new.rates)
    np.testing.assert_allclose(ref_new.T, ref_src.T, atol=1e-6)
    m = mapped.motion
    assert m.control_period_s == 0.033 and m.speed_mps == pytest.approx(0.08)
    assert m.trust_region_m == pytest.approx(0.08 * 0.033)  # σ = αΔt kept
    assert m.safety_margin_m == pytest.approx(0.11) and mapped.robot.preset == "gternal"
    # AP radius + body radius + d + 5 mm slack, above the scaled 0.105
    assert m.ap_keepout_m == pytest.approx(0.8 * 0.03 + 0.055 + 0.05 + 0.005)


def test_staging_poses_the_drive_in_reaches() -> None:
    from covcomm.export.robotarium import staging_poses
    from covcomm.export.robotarium_shim import drive_in_problems

    mapped, _ = map_scenario(load_scenario("paper-slow"))
    poses = staging_poses(mapped)
    assert poses.shape == (14, 3) and drive_in_problems(poses) == []
    c = poses[:, :2]
    d = np.sqrt(((c[:, None] - c[None]) ** 2).sum(axis=2))[np.triu_indices(14, 1)]
    assert d.min() >= 0.5
    # every point d ahead is ρ' inside the Robotarium's arena
    p = c + 0.05 * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    assert np.abs(p[:, 0]).max() <= 1.6 - 0.11 + 1e-9 and np.abs(p[:, 1]).max() <= 1 - 0.11 + 1e-9
    # headed towards their own start points
    to = mapped.initial_positions() - c
    np.testing.assert_allclose(np.arctan2(to[:, 1], to[:, 0]), poses[:, 2])


def test_ring_start_spread_to_the_margin() -> None:
    mapped, how = map_scenario(load_scenario("guarded-slow"))
    x = mapped.initial_positions()
    d = np.sqrt(((x[:, None] - x[None]) ** 2).sum(axis=2))[np.triu_indices(14, 1)]
    assert d.min() >= 2 * 0.11 + 0.02 - 1e-9
    assert mapped.robots.ring_radius_m == pytest.approx(0.28)
    assert any("ring_radius_m 0.2 -> 0.28" in n for n in how.notes)
    assert mapped.routing.margin == 0.002 and mapped.motion.protect_neighbours


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["robots.count=21", "robots.ring_radius_m=0.3",
          "access_points.positions=[[0.5,1],[1.5,1]]"],
         r"^robots\.count=21 exceeds 20, the largest team a Robotarium export takes"),
        (["motion.speed_mps=0.5"],
         r"^motion\.speed_mps=0\.5 maps to 0\.5 m/s \(scale 1\), above 0\.1211 m/s \(90% of the "
         r"0\.1345 m/s the gternal's wheels"),
        (["arena.vertices=[[0,0],[40,0],[40,1],[0,1]]",
          "access_points.positions=[[19.5,0.5],[20.5,0.5]]",
          "robots.ring_radius_m=0.3", "motion.safety_margin_m=0.1"],
         r"^arena\.vertices map to 0\.256 m² at most 0\.08 m wide \(scale 0\.08\): 14 cells "
         r"holding ρ' = 0\.11 m"),
    ],
)  # fmt: skip
def test_refusals_are_one_line(sets: list[str], message: str) -> None:
    with pytest.raises(ScenarioError, match=message) as e:
        map_scenario(apply_overrides(load_scenario("paper-slow"), sets))
    assert "\n" not in str(e.value)


def test_refusals_through_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sub"
    assert main(["export", "robotarium", "paper-fast", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "motion.speed_mps=0.5 maps to 0.5 m/s" in err
    assert main(["export", "robotarium", "paper-slow", "--out", str(out),
                 "--controller", "lloyd"]) == 2  # fmt: skip
    assert "--controller='lloyd' must be one of paper, guarded, robust" in capsys.readouterr().err
    assert main(["export", "robotarium", "paper-slow", "--out", str(out),
                 "--set", "robot.preset=epuck"]) == 2  # fmt: skip
    assert "robot.preset='epuck' is not a Robotarium robot" in capsys.readouterr().err
    assert not out.exists()


def test_rewrite_imports() -> None:
    src = (
        "from __future__ import annotations\n"
        "from typing import TYPE_CHECKING\n"
        "import numpy as np\n"
        "from covcomm import proximity\n"
        "from covcomm.geometry import (\n    SafeCells,\n    voronoi,\n)\n"
        "if TYPE_CHECKING:\n    from covcomm.scenario import Scenario\n"
        "def solve():\n    import piqp\n    return piqp\n"
        "def other():\n    from covcomm.loop import Simulation\n    return Simulation\n"
    )
    out = rewrite_imports(src, ALGORITHM_MODULES)
    assert "import proximity\n" in out and "from geometry import SafeCells, voronoi\n" in out
    assert "if TYPE_CHECKING:\n    pass\n" in out
    assert "    raise ImportError('piqp' + ' is not available on the Robotarium')\n" in out
    assert "    raise ImportError('covcomm.loop' + ' is not in this submission')\n" in out
    assert "import numpy as np\n" in out and "covcomm" not in out.replace("'covcomm.loop'", "")


def _run_in_pypi_simulator(folder: Path) -> str:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(MPLBACKEND="Agg", ROBOTARIUM_SHOW_FIGURE="0")
    proc = subprocess.run(
        [sys.executable, "main.py"], cwd=folder, env=env, capture_output=True, text=True,
        timeout=600, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


@pytest.mark.parametrize("name", ["paper-slow", "guarded-slow"])
def test_exported_submission_runs_in_the_robotarium_simulator(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import rps.robotarium

    assert not hasattr(rps.robotarium.Robotarium, "debug")  # the older release: PyPI 0.0.0
    out = tmp_path / name
    assert main(["export", "robotarium", name, "--out", str(out), *SHORT]) == 0
    printed = capsys.readouterr().out
    assert "q' = 1 q + (-1, -1) m; 14 gternal robots" in printed
    params = json.loads((out / "submission.json").read_text())
    assert params["n_robots"] == 14 and params["step_s"] == 0.033
    assert {f"{m}.py" for m in ALGORITHM_MODULES.values()} <= {p.name for p in out.iterdir()}
    stdout = _run_in_pypi_simulator(out)
    # the approach from the staging grid reaches the start, then 1 s (31 steps) of Algorithm 1
    found = re.search(r"At the start after (\d+) steps of approach \(every point within", stdout)
    assert found, stdout
    seconds = math.ceil((int(found.group(1)) + 1 + 31) * 0.033)
    assert f"Your simulation will take approximately {seconds} real seconds" in stdout
    assert "No errors in your simulation!" in stdout
    assert "collided" not in stdout and "outside the boundaries" not in stdout
    # and the Robotarium's V2 rules, counted by covcomm check
    assert main(["check", "robotarium", str(out)]) == 0
    report = capsys.readouterr().out
    assert "Your script will run on the Robotarium!" in report
    assert "0 boundary errors, 0 collision errors" in report and "ADMITTED" in report


def test_mapped_scenario_runs_in_the_robotarium_world(tmp_path: Path) -> None:
    sub = tmp_path / "sub"
    assert main(["export", "robotarium", "guarded-slow", "--out", str(sub), *SHORT]) == 0
    run = tmp_path / "run"
    argv = ["run", str(sub / "scenario.toml"), "--world", "robotarium", "--duration", "0.33"]
    assert main([*argv, "--out", str(run), "--quiet", "--no-figures"]) == 0
    rules = json.loads((run / "summary.json").read_text())["safety"]["robotarium"]
    assert rules["steps"] == 10 and rules["admitted"]
    assert rules["min_collision_distance_m"] > 0.135
    assert math.isfinite(rules["min_boundary_distance_m"])
    # a run directory exports too (its scenario.toml), keeping its Robotarium robot
    again = tmp_path / "again"
    sets = ["--set", "robot.preset=gritsbot"]
    (tmp_path / "empty").mkdir()
    assert main(["export", "robotarium", str(tmp_path / "empty"), "--out", str(again)]) == 2
    assert main(["export", "robotarium", str(run), "--out", str(again), *sets]) == 0
    assert load_scenario(str(again / "scenario.toml")).robot.preset == "gritsbot"
    assert main(["export", "robotarium", str(run), "--out", str(again)]) == 2  # not empty


def test_exported_modules_plan_what_the_package_plans(tmp_path: Path) -> None:
    """What is deployed is what was tested: the submission's plain modules, built from
    submission.json, plan bit for bit the steps the package's network plans for the mapped
    scenario (40 steps from the start: the first ones wait for feasible routes, then the robots
    move), with none of the testbed's packages, PIQP, MuJoCo or rerun loaded."""
    from covcomm.loop.controller import build_network

    sub = tmp_path / "sub"
    assert main(["export", "robotarium", "guarded-slow", "--out", str(sub), *SHORT]) == 0
    mapped = load_scenario(str(sub / "scenario.toml"))
    net = build_network(mapped)
    start = json.loads((sub / "submission.json").read_text())["approach"]["start_m"]
    np.testing.assert_allclose(start, mapped.initial_positions(), atol=1e-12)
    state, x = net.initial_state(14), np.array(start)
    ours = []
    for _ in range(40):
        out = net.step(x, state)
        state, x = out.state, x + out.plan.steps
        ours.append(out.plan.steps)
    snippet = (
        "import json, sys, numpy as np\n"
        "import main\n"
        "p = main.load_parameters()\n"
        "net = main.build_network(p)\n"
        "state, x = net.initial_state(14), np.array(p['approach']['start_m'])\n"
        "steps = []\n"
        "for _ in range(40):\n"
        "    out = net.step(x, state)\n"
        "    state, x = out.state, x + out.plan.steps\n"
        "    steps.append(out.plan.steps.tolist())\n"
        "print(json.dumps([steps, sorted(m for m in sys.modules if m.split('.')[0] in "
        "('covcomm', 'piqp', 'qpsolvers', 'mujoco', 'rerun'))]))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-c", snippet], cwd=sub, env=env, capture_output=True, text=True,
        timeout=300, check=True,
    )  # fmt: skip
    theirs, loaded = json.loads(proc.stdout)
    assert loaded == []
    np.testing.assert_array_equal(np.array(theirs), np.array(ours))
    assert np.abs(np.array(ours)).max() > 0  # the robots do move
