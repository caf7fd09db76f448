"""`Simulation.run` and `Simulation.step` refuse what they would otherwise coerce."""

from __future__ import annotations

import numpy as np
import pytest

from covcomm import Simulation, load_scenario


@pytest.fixture(scope="module")
def sim() -> Simulation:
    s = Simulation.from_scenario(load_scenario("paper-fast"), world="kinematic")
    s.reset()
    return s


@pytest.mark.parametrize("steps", [1.5, "3", True, 2.0, None], ids=repr)
def test_run_takes_an_integer_number_of_steps(sim: Simulation, steps: object) -> None:
    k = sim.k
    with pytest.raises(
        TypeError, match=rf"steps must be an integer number of steps, got {steps!r}"
    ):
        sim.run(steps)  # type: ignore[arg-type]
    assert sim.k == k  # refused before anything ran


def test_run_takes_numpy_integers(sim: Simulation) -> None:
    k = sim.k
    assert sim.run(np.int64(2)).steps == 2 and sim.k == k + 2


@pytest.mark.parametrize("dtype", [bool, complex, object, str])
def test_step_refuses_commands_that_are_not_real_numbers(sim: Simulation, dtype: type) -> None:
    x = sim.world.positions().copy()
    u = np.zeros((sim.n_robots, 2)).astype(dtype)
    with pytest.raises(TypeError, match=r"velocities must be real numbers, got an array of dtype"):
        sim.step(u)
    np.testing.assert_array_equal(sim.world.positions(), x)


def test_step_takes_integer_commands(sim: Simulation) -> None:
    x = sim.world.positions().copy()
    record = sim.step(np.zeros((sim.n_robots, 2), dtype=np.int32))
    np.testing.assert_array_equal(record.positions, x)
    np.testing.assert_array_equal(sim.world.positions(), x)  # u = 0 moves nothing
