"""The team-controller registry: names, ``module:Class``, the scenario key and the CLI flag."""

from __future__ import annotations

import numpy as np
import pytest

from covcomm.cli import main
from covcomm.comms import MessageController
from covcomm.loop import PaperController, Simulation
from covcomm.scenario import ScenarioError, apply_overrides, load_scenario
from covcomm.teams import controller_class, controller_names, register
from covcomm.teams.guarded import GuardedController


def test_builtin_names_registered() -> None:
    names = controller_names()
    assert {"paper", "guarded"} <= set(names)
    assert list(names) == sorted(names)
    assert controller_class("paper") is PaperController
    assert controller_class("guarded") is GuardedController


def test_module_class_goes_through_the_same_door() -> None:
    assert controller_class("covcomm.loop.controller:PaperController") is PaperController


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("gaurded", r"controller='gaurded' is not a registered controller; did you mean guarded\?"),
        ("no_such_module_x:Foo", r"module 'no_such_module_x' does not import \(ModuleNotFound"),
        ("covcomm.loop:NoSuch", r"module 'covcomm.loop' has no class 'NoSuch'"),
        ("covcomm.loop:RunStatus", r"class RunStatus is not a team controller \(no reset, plan"),
    ],
)
def test_bad_specs_name_the_value(spec: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message) as e:
        controller_class(spec)
    assert e.value.path == "controller"


def test_register_refuses_a_taken_name_and_a_non_controller() -> None:
    with pytest.raises(ValueError, match="controller 'paper' is registered already"):
        register("paper")(GuardedController)
    with pytest.raises(ValueError, match="lacks reset, plan, from_scenario"):
        register("nothing")(type("Nothing", (), {}))


def test_scenario_key_default_and_syntax() -> None:
    assert load_scenario("paper-slow").controller == "paper"
    s = apply_overrides(load_scenario("paper-slow"), ["controller=guarded"])
    assert s.controller == "guarded"
    with pytest.raises(ScenarioError, match=r"controller=\"a b\" must be a registered name"):
        apply_overrides(load_scenario("paper-slow"), ['controller="a b"'])


def _positions(scenario_name: str, overrides: list[str], steps: int) -> np.ndarray:
    s = apply_overrides(load_scenario(scenario_name), overrides)
    sim = Simulation.from_scenario(s, world="kinematic")
    sim.reset()
    return np.stack([sim.step().positions for _ in range(steps)])


def test_guarded_controller_runs_guarded_fast_exactly() -> None:
    """``controller = "guarded"`` on paper-fast is guarded-fast, bit for bit."""
    a = _positions("paper-fast", ["controller=guarded"], 40)
    b = _positions("guarded-fast", [], 40)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _positions("paper-fast", [], 40))


def test_paper_with_comms_is_message_passing() -> None:
    s = apply_overrides(load_scenario("paper-slow"), ["comms.loss=reliability"])
    assert isinstance(Simulation.from_scenario(s, world="kinematic").controller, MessageController)
    s = apply_overrides(s, ["controller=guarded"])
    sim = Simulation.from_scenario(s, world="kinematic")
    assert isinstance(sim.controller, MessageController)
    assert sim.controller.network.router.margin == 0.002


def test_cli_unknown_controller_exits_2(capsys: pytest.CaptureFixture[str], tmp_path) -> None:  # noqa: ANN001
    out = tmp_path / "run"
    code = main(["run", "paper-slow", "--world", "kinematic", "--controller", "lloid",
                 "--out", str(out)])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: controller='lloid' is not a registered controller")
    assert "\n" not in err
    assert not out.exists()
