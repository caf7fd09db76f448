"""The robust controller exported to the Robotarium: κ calibrated on the Robotarium's model at
export time and written to submission.json, the submission's plain modules plan bit for bit
what the package's RobustController plans, its routing reference runs on cvxopt with qpsolvers
and PIQP absent, and the submission runs in the Robotarium's PyPI simulator and is admitted.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from covcomm.channel import links
from covcomm.cli import main
from covcomm.coverage import evaluate
from covcomm.export.robotarium import map_scenario
from covcomm.export.robotarium_robust import margin_parameters, robotarium_governor
from covcomm.geometry import voronoi
from covcomm.loop.margins import MarginPolicy
from covcomm.routing import solve_reference
from covcomm.scenario import ScenarioError, apply_overrides, load_scenario
from covcomm.sim.robotarium_world import RobotariumWorld
from covcomm.teams.robust import RobustController, RobustOptions, kappa_from_overshoot

SHORT = ["--set", "run.duration_s=1"]
#: Modules a submission must not load.
TESTBED = ("covcomm", "piqp", "qpsolvers", "mujoco", "rerun")


@pytest.fixture(scope="module")
def submission(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("robust") / "sub"
    argv = ["export", "robotarium", "paper-slow", "--controller", "robust", "--out", str(out)]
    assert main([*argv, *SHORT]) == 0
    return out


def _in_submission(folder: Path, snippet: str) -> object:
    """Run ``snippet`` in the submission folder without the testbed on the path, with
    qpsolvers and PIQP refused at import; what it prints, as JSON."""
    block = (
        "import importlib.abc, sys\n"
        "class _No(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name.split('.')[0] in ('qpsolvers', 'piqp', 'mujoco', 'rerun', 'covcomm'):\n"
        "            raise ImportError(name + ' is not available on the Robotarium')\n"
        "sys.meta_path.insert(0, _No())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-c", block + snippet], cwd=folder, env=env, capture_output=True,
        text=True, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def test_kappa_is_calibrated_on_the_robotarium_model(submission: Path) -> None:
    p = json.loads((submission / "submission.json").read_text())
    assert p["controller"] == "robust"
    g = p["robust"]
    # The Euler chord of the Robotarium's step: 1.25 % at α = 0.1 m/s, d = 0.05 m
    # (tests/sim/test_calibration.py has its closed form).
    assert 0.012 < g["overshoot"] < 0.013
    assert g["kappa"] == pytest.approx(kappa_from_overshoot(g["overshoot"]), rel=1e-12)
    assert g["plan_speed_mps"] == pytest.approx(0.1 / (1 + g["kappa"]), rel=1e-12)
    assert g["options"]["kappa"] == g["kappa"]
    mapped = load_scenario(str(submission / "scenario.toml"))
    assert mapped.controller == "robust" and mapped.motion.protect_neighbours
    again = robotarium_governor(mapped)
    assert again.kappa == g["kappa"] and again.overshoot == g["overshoot"]
    given = robotarium_governor(mapped, RobustOptions(kappa=0.3))
    assert given.kappa == 0.3 and given.overshoot is None


def test_exported_robust_plans_what_the_package_plans(submission: Path) -> None:
    """What is deployed is what was tested: 50 steps from the start of the package's robust
    controller (built as the testbed builds it in the Robotarium's model, κ given) and of the
    submission's, bit for bit, none of the testbed's packages loaded there."""
    p = json.loads((submission / "submission.json").read_text())
    mapped = load_scenario(str(submission / "scenario.toml"))
    ours_c = RobustController.from_scenario(
        mapped,
        RobotariumWorld.from_scenario(mapped),
        options=RobustOptions(kappa=p["robust"]["kappa"]),
    )
    ours_c.reset(14)
    x, ours = np.array(p["approach"]["start_m"]), []
    for _ in range(50):
        steps = ours_c.plan(x, previous=None).plan.steps
        x = x + steps
        ours.append(steps)
    snippet = (
        "import json, sys, numpy as np\n"
        "import main\n"
        "p = main.load_parameters()\n"
        "c = main.build_controller(p)\n"
        "c.reset(14)\n"
        "x, steps = np.array(p['approach']['start_m']), []\n"
        "for _ in range(50):\n"
        "    s = c.plan(x, previous=None).plan.steps\n"
        "    x = x + s\n"
        "    steps.append(s.tolist())\n"
        "print(json.dumps([steps, type(c).__name__, c.governor.kappa, sorted(m for m in "
        f"sys.modules if m.split('.')[0] in {TESTBED!r})]))\n"
    )
    theirs, name, kappa, loaded = _in_submission(submission, snippet)
    assert name == "RobustController" and kappa == p["robust"]["kappa"] and loaded == []
    ours = np.array(ours)
    np.testing.assert_array_equal(np.array(theirs), ours)
    # the governor binds: the trust region's αΔt steps are cut to α_plan Δt
    norms = np.sqrt((ours**2).sum(axis=2))
    assert norms.max() == pytest.approx(p["robust"]["plan_speed_mps"] * 0.033, rel=1e-12)


#: In the submission: its controller reset for 14 robots, their links and rates at the start.
_AT_START = (
    "import json, numpy as np\n"
    "import main\n"
    "from channel import links\n"
    "from coverage import evaluate\n"
    "from geometry import voronoi\n"
    "p = main.load_parameters()\n"
    "c = main.build_controller(p)\n"
    "c.reset(14)\n"
    "net = c.inner.network\n"
    "x = np.array(p['approach']['start_m'])\n"
    "lk = links(x, net.access_points, net.channel)\n"
    "rates = evaluate(voronoi(x, net.arena), net.density, net.sensing).rates\n"
)


def test_restoration_reference_runs_on_cvxopt(submission: Path) -> None:
    """The feasibility restoration's reference solve in the submission (qpsolvers and PIQP
    refused) gives the multipliers PIQP gives in the package."""
    mapped = load_scenario(str(submission / "scenario.toml"))
    x = mapped.initial_positions()
    lk = links(x, mapped.access_points(), mapped.channel())
    rates = evaluate(voronoi(x, mapped.arena()), mapped.density(), mapped.sensing()).rates
    ref = solve_reference(lk, rates, weight=1.0, margin=mapped.routing.margin)
    snippet = (
        _AT_START + "lam = c.restoration.check(2.0, lk, rates)\n"
        "print(json.dumps([lam.tolist(), c.restoration.counts['warm_starts'], "
        "c.restoration.margin]))\n"
    )
    lam, warm, margin = _in_submission(submission, snippet)
    assert warm == 1 and margin == 0.002
    np.testing.assert_allclose(lam, ref.lam, rtol=1e-5, atol=1e-7)


def test_restoration_serves_an_infeasible_network_on_cvxopt(submission: Path) -> None:
    """With rates 40 × the start's no routing meets every c_i ≥ m: the submission's check
    (cvxopt) finds it infeasible, names robots to relay and warm-starts the multipliers at
    the least-shortfall routing, as the package does with PIQP (cvxopt ended the shortfall
    QP at a singular KKT matrix and its answer was dropped: no relay, no warm start on the
    Robotarium)."""
    snippet = (
        _AT_START + "rates = 40 * rates\n"
        "lam = c.restoration.check(2.0, lk, rates)\n"
        "e = c.restoration.events[-1]\n"
        "print(json.dumps([None if lam is None else lam.tolist(), "
        "c.restoration.counts['warm_starts'], e['action'], e['robots']]))\n"
    )
    lam, warm, action, robots = _in_submission(submission, snippet)
    assert action == "relay" and len(robots) > 0
    assert lam is not None and warm == 1
    assert np.isfinite(lam).all() and min(lam) >= 0.0 and max(lam) > 0.0


def test_robust_submission_runs_in_the_robotarium_simulator(
    submission: Path, capsys: pytest.CaptureFixture
) -> None:
    import rps.robotarium

    assert not hasattr(rps.robotarium.Robotarium, "debug")  # the older release: PyPI 0.0.0
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(MPLBACKEND="Agg", ROBOTARIUM_SHOW_FIGURE="0")
    proc = subprocess.run(
        [sys.executable, "main.py"], cwd=submission, env=env, capture_output=True, text=True,
        timeout=600, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stderr == ""
    assert "robust: planning at 0.0975 m/s = alpha / (1 + 0.0254)" in proc.stdout
    assert "No errors in your simulation!" in proc.stdout
    assert main(["check", "robotarium", str(submission)]) == 0
    report = capsys.readouterr().out
    assert "0 boundary errors, 0 collision errors" in report and "ADMITTED" in report


def test_export_states_kappa(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sub"
    assert main(["export", "robotarium", "robust-slow", "--out", str(out), *SHORT]) == 0
    printed = capsys.readouterr().out
    assert "  controller robust\n" in printed
    assert (
        "  robust: speed governor kappa 0.02539 (= 2M/(1-M), M = 0.01254 the point-speed "
        "overshoot measured in the Robotarium's model); plans at alpha_plan 0.09752 m/s"
    ) in printed


def test_margin_policy_is_the_testbeds_in_the_robotarium_model() -> None:
    src = apply_overrides(
        load_scenario("guarded-slow"),
        ["actuation.latency_s=0.066", "localization.noise_std_m=0.002"],
    )
    mapped, _ = map_scenario(src, controller="robust")
    ours = MarginPolicy(**margin_parameters(mapped))
    testbed = MarginPolicy.from_scenario(mapped, RobotariumWorld.from_scenario(mapped))
    assert vars(ours) == vars(testbed) and ours.latency_s == 0.066
    assert ours.localization_margin_m == pytest.approx(4 * 0.002)


def test_controller_without_an_export_is_refused_in_one_line() -> None:
    with pytest.raises(
        ScenarioError,
        match=r"^controller='lloyd' has no Robotarium export \(the exported controllers are "
        r"paper, guarded, robust: choose one with --controller\)$",
    ):
        map_scenario(apply_overrides(load_scenario("paper-slow"), ["controller=lloyd"]))
    # --controller replaces it
    mapped, _ = map_scenario(
        apply_overrides(load_scenario("paper-slow"), ["controller=lloyd"]), controller="paper"
    )
    assert mapped.controller == "paper" and mapped.routing.margin == 0.0


def test_the_submissions_controller_runs_in_the_testbed(submission: Path) -> None:
    """``controller = covcomm.export.robotarium_robust:SubmissionRobustController`` runs the
    mapped scenario in any world with the submission's κ (for its verdict)."""
    from covcomm import Simulation

    p = json.loads((submission / "submission.json").read_text())
    spec = "controller=covcomm.export.robotarium_robust:SubmissionRobustController"
    mapped = apply_overrides(load_scenario(str(submission / "scenario.toml")), [spec])
    sim = Simulation.from_scenario(mapped, world="robotarium")
    assert sim.controller.governor.kappa == p["robust"]["kappa"]
    sim.reset()
    sim.run(50)
    # planning at α_plan, the Euler chord stays below α (at most 1.0126 α_plan)
    speed = float(sim.world.monitors.max_point_speed.max())
    assert p["robust"]["plan_speed_mps"] <= speed < 0.1
