"""The Gymnasium and PettingZoo environments: their libraries' checkers, seeding, the local
observation, the reward, the episode's end and the world's report in ``info``."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import covcomm.envs
from covcomm import Simulation
from covcomm.envs import CoverageEnv, CoverageParallelEnv, clip_velocities
from covcomm.scenario import load_scenario

#: check_env's only complaint: c_i, λ_i and the gradients are unbounded (as in Gymnasium's own
#: MuJoCo environments, whose observation boxes are infinite too).
_INFINITE_BOUNDS = ("minimum value is -infinity", "maximum value is infinity")


def _short(name: str, duration_s: float, **run) -> object:
    s = load_scenario(name)
    return dataclasses.replace(s, run=dataclasses.replace(s.run, duration_s=duration_s, **run))


def _toward_centre(env: CoverageEnv) -> np.ndarray:
    """Every robot at full speed toward the arena's centre (they meet, and collide)."""
    x = env.sim.world.positions()
    d = env.sim.scenario.arena().centroid - x
    return env.speed_mps * d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize(
    ("world", "safety_filter"), [("kinematic", False), ("kinematic", True), ("mujoco", True)]
)
def test_gymnasium_check_env(world, safety_filter):
    env = gymnasium.make(
        "covcomm/Coverage-v0", scenario="guarded-fast", world=world, safety_filter=safety_filter
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    other = [
        str(w.message) for w in caught if not any(b in str(w.message) for b in _INFINITE_BOUNDS)
    ]
    assert other == []
    env.close()


@pytest.mark.parametrize(("world", "cycles"), [("kinematic", 30), ("mujoco", 10)])
def test_pettingzoo_parallel_api(world, cycles):
    env = CoverageParallelEnv("guarded-fast", world=world, safety_filter=world == "kinematic")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=cycles)
    assert [str(w.message) for w in caught] == []
    assert env.possible_agents == [f"robot_{i}" for i in range(14)]


def test_make_builds_the_contract():
    env = gymnasium.make(
        "covcomm/Coverage-v0", scenario="paper-fast", world="kinematic", safety_filter=False
    )
    assert covcomm.envs.ENV_ID in gymnasium.registry
    u = env.unwrapped
    assert isinstance(u, CoverageEnv)
    assert isinstance(u.sim, Simulation) and u.sim.world_name == "kinematic"
    alpha = load_scenario("paper-fast").motion.speed_mps
    assert env.action_space.shape == (14, 2)
    assert (env.action_space.low == -np.float32(alpha)).all()
    assert (env.action_space.high == np.float32(alpha)).all()
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    assert obs["position"].dtype == np.float32 and obs["neighbour_mask"].dtype == np.int8
    _, reward, terminated, truncated, info = env.step(np.zeros((14, 2), dtype=np.float32))
    assert isinstance(reward, float) and not terminated and not truncated
    assert isinstance(info["contacts"], int) and isinstance(info["min_point_separation_m"], float)
    with pytest.raises(ValueError, match="render_mode='human' is not one of None, 'rgb_array'"):
        CoverageEnv("paper-fast", world="kinematic", render_mode="human")
    # the episode's length, in control steps: paper-fast runs 30 s at Δt = 0.01 s
    assert env.spec.max_episode_steps == u.max_steps == 3000
    assert env.render() is None  # no render mode


def test_make_with_max_episode_steps_keeps_it():
    env = gymnasium.make(
        "covcomm/Coverage-v0", scenario="paper-fast", world="kinematic", max_episode_steps=3
    )
    assert env.spec.max_episode_steps == 3
    env.reset(seed=0)
    ends = [env.step(np.zeros((14, 2), np.float32))[3] for _ in range(3)]
    assert ends == [False, False, True]


def test_rgb_array_renders_frames_of_the_stated_size():
    env = gymnasium.make(
        "covcomm/Coverage-v0", scenario="guarded-fast", world="kinematic", safety_filter=True,
        render_mode="rgb_array", render_size=(320, 240),
    )  # fmt: skip
    assert "rgb_array" in env.metadata["render_modes"]
    with pytest.raises(RuntimeError, match=r"render\(\) before reset\(\)"):
        env.unwrapped.render()
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray) and first.shape == (240, 320, 3)
    assert first.dtype == np.uint8 and np.ptp(first.astype(int)) > 100
    for _ in range(30):  # the robots move once routes are built (after ~6 steps)
        env.step(np.full((14, 2), 0.3, np.float32))
    later = env.render()
    assert later.shape == (240, 320, 3) and not np.array_equal(first, later)
    assert later is not env.render()  # each call its own array
    env.close()
    default = CoverageEnv("guarded-fast", world="kinematic", render_mode="rgb_array")
    default.reset(seed=0)
    assert default.render().shape == (480, 480, 3) == (*covcomm.envs.RENDER_SIZE[::-1], 3)
    default.close()
    parallel = CoverageParallelEnv("guarded-fast", world="kinematic", render_mode="rgb_array",
                                   render_size=(64, 48))  # fmt: skip
    parallel.reset(seed=0)
    assert parallel.render().shape == (48, 64, 3)
    parallel.close()


@pytest.mark.parametrize(
    ("size", "message"),
    [((321, 240), "width 321 must be an even number"), ((64, 8), "height 8 must be"),
     ("big", "must be \\(width, height\\)")],
)  # fmt: skip
def test_bad_render_size_names_the_value(size, message):
    with pytest.raises(ValueError, match=f"render_size=.*{message}"):
        CoverageEnv("paper-fast", world="kinematic", render_mode="rgb_array", render_size=size)


def test_reset_seeds_the_scenario_and_episodes_repeat():
    a = CoverageEnv("guarded-fast", world="kinematic", safety_filter=True)
    b = CoverageEnv("guarded-fast", world="kinematic", safety_filter=True)
    _, info = a.reset(seed=7)
    assert a.sim.scenario.seed == 7 and info["scenario_seed"] == 7
    sim = a.sim
    a.reset(seed=7)
    assert a.sim is sim  # same episode scenario: same Simulation
    _, info_next = a.reset()  # drawn from np_random, seeded by the last seeded reset
    b.reset(seed=7)
    _, info_b = b.reset()
    assert info_next["scenario_seed"] == info_b["scenario_seed"] == a.sim.scenario.seed
    assert a.sim is not sim
    rng = np.random.default_rng(3)
    actions = [rng.uniform(-0.5, 0.5, (14, 2)) for _ in range(30)]
    runs = []
    for env in (a, b):
        obs, _ = env.reset(seed=11)
        trajectory = [obs]
        for u in actions:
            trajectory.append(env.step(u)[0])
        runs.append(trajectory)
    for oa, ob in zip(*runs, strict=True):
        for key in oa:
            assert np.array_equal(oa[key], ob[key]), key


def test_local_observation_matches_the_perception():
    env = CoverageEnv("guarded-fast", world="kinematic")
    env.reset(seed=0)
    for _ in range(150):  # let routing settle and the robots spread a little
        obs, *_ = env.step(np.full((14, 2), 0.05))
    seen = env.perception
    x = seen.positions
    n = 14
    np.testing.assert_allclose(obs["rate"].sum(), seen.coverage.coverage, rtol=1e-6)  # eq. 4
    np.testing.assert_array_equal(obs["position"], x.astype(np.float32))
    lk = seen.links
    for i in range(n):
        voronoi = set(seen.tessellation.neighbours(i).tolist())
        radio = set(lk.dst[(lk.src == i) & (lk.dst < n)].tolist())
        expected = sorted(voronoi | radio, key=lambda j: (np.linalg.norm(x[j] - x[i]), j))
        k = len(expected)
        assert obs["neighbour_mask"][i].tolist() == [1] * k + [0] * (n - 1 - k)
        np.testing.assert_allclose(
            obs["neighbour_offsets"][i, :k], x[expected] - x[i], rtol=0, atol=1e-6
        )
        assert not obs["neighbour_offsets"][i, k:].any()
        np.testing.assert_allclose(
            obs["neighbour_constraint"][i, :k], seen.routing.c[expected], rtol=1e-6
        )
        reliability = env.network.channel.reliability(np.linalg.norm(x[expected] - x[i], axis=1))
        np.testing.assert_allclose(obs["neighbour_reliability"][i, :k], reliability, atol=1e-6)
    ap = env.scenario.access_points()
    np.testing.assert_allclose(obs["ap_offsets"], ap[None] - x[:, None], atol=1e-6)
    ap_gap = (
        np.linalg.norm(x[:, None] - ap[None], axis=2).min(axis=1) - env.scenario.motion.ap_keepout_m
    )
    slack = np.minimum(seen.safe.slack(x), ap_gap)
    assert (ap_gap < seen.safe.slack(x)).any()  # the keep-outs matter here
    np.testing.assert_allclose(obs["safe_slack"], slack, atol=1e-7)


def test_parallel_agents_see_and_earn_what_the_team_env_does():
    team = CoverageEnv("guarded-fast", world="kinematic", safety_filter=True)
    par = CoverageParallelEnv("guarded-fast", world="kinematic", safety_filter=True)
    obs_t, _ = team.reset(seed=2)
    obs_p, _ = par.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(40):
        u = rng.uniform(-0.5, 0.5, (14, 2))
        obs_t, r_t, *_, info_t = team.step(u)
        obs_p, r_p, *_, info_p = par.step({f"robot_{i}": u[i] for i in range(14)})
        assert set(r_p.values()) == {r_t}
        for i in range(14):
            agent = f"robot_{i}"
            for key in obs_t:
                assert np.array_equal(obs_p[agent][key], obs_t[key][i]), key
            assert np.array_equal(info_p[agent]["velocity"], info_t["velocities"][i])
            assert info_p[agent]["filter_status"] == info_t["filter_status"][i]
            assert info_p[agent]["contacts"] == info_t["contacts"]
    # An agent left out stands still; an unknown one is an error.
    _, _, _, _, infos = par.step({"robot_1": np.array([0.1, 0.0])})
    assert not infos["robot_0"]["velocity"].any()
    with pytest.raises(ValueError, match="unknown agent 'robot_99'"):
        par.step({"robot_99": np.zeros(2)})
    with pytest.raises(ValueError, match=r"action of robot_0 must be \(2,\), got shape \(3,\)"):
        par.step({"robot_0": np.zeros(3)})


def test_rewards_add_up_to_the_coverage_gained():
    env = CoverageEnv("guarded-fast", world="kinematic")
    raw = CoverageEnv("guarded-fast", world="kinematic", normalize_reward=False)
    _, info0 = env.reset(seed=0)
    raw.reset(seed=0)
    total, total_raw = 0.0, 0.0
    rng = np.random.default_rng(5)
    for _ in range(60):
        u = rng.uniform(-0.5, 0.5, (14, 2))
        _, r, *_, info = env.step(u)
        _, r_raw, *_ = raw.step(u)
        total += r
        total_raw += r_raw
        np.testing.assert_allclose(r * env.sim.phi_mass, r_raw, rtol=1e-12, atol=1e-18)
    gained = info["coverage"] - info0["coverage"]
    assert gained != 0
    np.testing.assert_allclose(total_raw, gained, rtol=1e-9)
    np.testing.assert_allclose(total, info["coverage_fraction"] - info0["coverage_fraction"])


def test_info_reports_the_worlds_interval():
    """``contacts`` and ``min_point_separation_m`` are the world's report; summed and
    minimised over an episode they are the world's monitors."""
    env = CoverageEnv("guarded-fast", world="kinematic")
    env.reset(seed=0)
    contacts, separation = 0, np.inf
    for _ in range(40):
        t = env.transition(clip_velocities(_toward_centre(env), env.speed_mps, 14))
        assert t.info["contacts"] == len(t.record.world.contacts)
        assert t.info["min_point_separation_m"] == t.record.world.min_point_separation_m
        contacts += t.info["contacts"]
        separation = min(separation, t.info["min_point_separation_m"])
    monitors = env.sim.world.monitors
    assert contacts > 0
    assert contacts == sum(monitors.contact_events.values())
    assert separation == monitors.min_point_separation_m


def test_actions_are_clipped_to_the_speed_bound():
    env = CoverageEnv("paper-fast", world="kinematic")
    env.reset(seed=0)
    alpha = env.speed_mps
    u = np.tile([[30.0, -40.0], [0.3, 0.1]], (7, 1))
    *_, info = env.step(u)
    sent = info["velocities"]
    np.testing.assert_allclose(sent[0], [0.6 * alpha, -0.8 * alpha])  # scaled, direction kept
    np.testing.assert_array_equal(sent[1], [0.3, 0.1])
    assert (np.hypot(*sent.T) <= alpha * (1 + 1e-15)).all()
    with pytest.raises(ValueError, match=r"action must be \(14, 2\), got shape \(2, 2\)"):
        env.step(np.zeros((2, 2)))


def test_truncated_at_the_scenario_duration():
    env = CoverageEnv(_short("guarded-fast", 0.05), world="kinematic")
    env.reset(seed=0)
    ends = [env.step(np.zeros((14, 2)))[2:4] for _ in range(5)]
    assert ends == [(False, False)] * 4 + [(False, True)]
    with pytest.raises(RuntimeError, match="the episode has ended"):
        env.step(np.zeros((14, 2)))


def test_terminated_on_convergence():
    """Standing still while routing settles converges (Converged: still, feasible, free)."""
    env = CoverageEnv(_short("guarded-fast", 10.0), world="kinematic")
    env.reset(seed=0)
    steps, terminated = 0, False
    while not terminated and steps < 1000:
        _, _, terminated, truncated, info = env.step(np.zeros((14, 2)))
        steps += 1
    assert terminated and not truncated and info["converged"]
    assert steps > 100  # a whole convergence window (1 s) of stillness first
    keep_going = CoverageEnv(
        _short("guarded-fast", 10.0, stop_when_converged=False), world="kinematic"
    )
    keep_going.reset(seed=0)
    for _ in range(steps):
        _, _, terminated, _, info = keep_going.step(np.zeros((14, 2)))
        assert not terminated
    assert info["converged"]


def test_leaving_the_arena_ends_the_episode():
    """The kinematic world has no walls: a point driven out ends the episode as invalid."""
    env = CoverageEnv("paper-fast", world="kinematic")
    obs, _ = env.reset(seed=0)
    u = np.zeros((14, 2))
    u[0] = [-env.speed_mps, 0.0]  # robot 0 starts near x = 0.1: out within ~0.3 s
    for _ in range(200):
        last = obs
        obs, reward, terminated, truncated, info = env.step(u)
        if terminated:
            break
    assert terminated and not truncated
    assert "robots [0] are outside the arena" in info["invalid_state"]
    assert reward == 0.0
    for key in obs:
        assert np.array_equal(obs[key], last[key])
