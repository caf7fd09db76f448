"""Start layouts: grid and random are feasible by construction, or refused naming why."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from covcomm.scenario import ScenarioError, apply_overrides, check_feasible_start, load_scenario


def _scenario(*overrides: str):  # noqa: ANN202
    return apply_overrides(load_scenario("guarded-fast"), list(overrides))


@pytest.mark.parametrize("layout", ["grid", "random"])
@pytest.mark.parametrize("count", [14, 40, 60])
def test_layout_is_feasible_by_construction(layout: str, count: int) -> None:
    s = _scenario(f"robots.count={count}", f"robots.layout={layout}", "seed=3")
    x = s.initial_positions()
    assert x.shape == (count, 2)
    rho = s.motion.safety_margin_m
    assert pdist(x).min() >= 2.25 * rho * (1 - 1e-12)
    assert (s.arena().wall_distance(x) >= rho).all()
    d_ap = np.linalg.norm(x[:, None] - s.access_points()[None], axis=2)
    assert (d_ap >= s.motion.ap_keepout_m).all()
    # Connected to an AP through links of full reliability (distance <= inner_m).
    inner = s.channel.inner_m * (1 + 1e-9)
    reached = (d_ap <= inner).any(axis=1)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    for _ in range(count):
        reached = reached | (d[:, reached] <= inner).any(axis=1)
    assert reached.all()
    check_feasible_start(s)  # routes with every c_i >= 0 exist


def test_random_layout_is_seeded() -> None:
    a = _scenario("robots.count=30", "robots.layout=random", "seed=1").initial_positions()
    b = _scenario("robots.count=30", "robots.layout=random", "seed=1").initial_positions()
    c = _scenario("robots.count=30", "robots.layout=random", "seed=2").initial_positions()
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_rings_stay_the_default_and_hint_at_layouts() -> None:
    assert load_scenario("paper-slow").robots.layout == "rings"
    with pytest.raises(ScenarioError, match=r'robots.layout="grid" or "random" fits larger'):
        _scenario("robots.count=40")


def test_too_many_robots_names_the_constraint_and_the_fix() -> None:
    with pytest.raises(
        ScenarioError,
        match=r'robots.layout="grid" fits only \d+ of robots.count=400 robots .*lower '
        r"robots.count or robots.spacing_m, enlarge arena.vertices",
    ):
        _scenario("robots.count=400", "robots.layout=grid")


def test_spacing_beyond_radio_range_is_refused() -> None:
    with pytest.raises(ScenarioError, match=r"robots.spacing_m=0.4 exceeds channel.inner_m=0.3"):
        _scenario("robots.layout=grid", "robots.spacing_m=0.4")
    with pytest.raises(ScenarioError, match=r"less than 2\*motion.safety_margin_m=0.16"):
        _scenario("robots.layout=random", "robots.spacing_m=0.1")


def test_bad_layout_name() -> None:
    with pytest.raises(ScenarioError, match=r'robots.layout="gird" must be one of rings, grid, '
                       r"random; did you mean grid\?"):  # fmt: skip
        _scenario("robots.layout=gird")
