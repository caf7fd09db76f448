"""One agent per robot: :class:`CoverageParallelEnv`, a PettingZoo ``ParallelEnv``.

The same loop as :class:`~covcomm.envs.CoverageEnv` (which it drives), split per robot: agent
``robot_i`` observes robot i's local observation (:mod:`covcomm.envs.observation`) and commands
its own velocity, a ``Box(−α, α, (2,), float32)`` in m/s.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from covcomm.envs.coverage import RENDER_SIZE, CoverageEnv, clip_velocities
from covcomm.envs.observation import LocalObservation
from covcomm.loop import Simulation
from covcomm.scenario import Scenario
from covcomm.sim.world import ContactEvent, ContactKind

__all__ = ["CoverageParallelEnv"]


class CoverageParallelEnv(ParallelEnv):
    """The coverage-and-routing team, one PettingZoo agent per robot.

    Takes the keywords of :class:`~covcomm.envs.CoverageEnv`.

    Notes
    -----
    *Actions*: ``{"robot_i": (2,) m/s}``; an agent left out of the dict stands still (zero
    command). Each is scaled down to ‖u_i‖ ≤ α (direction kept); with ``safety_filter=True`` the
    team's command is filtered as one (each robot's QP keeps its neighbours' rows).

    *Rewards*: the team's ΔH (as in ``CoverageEnv``) to every agent — coverage is a team
    objective and a robot's own r_i changes with its neighbours' moves.

    *Terminations / truncations*: the team's, given to every agent; all agents leave
    ``agents`` together when the episode ends.

    *Infos* per agent: the team's ``t_s``, ``contacts``, ``min_point_separation_m``,
    ``min_body_gap_m``, ``coverage``, ``coverage_fraction``, ``converged``; its own
    ``velocity`` (the (2,) command sent) and ``own_contacts`` (the step's contact events
    involving this robot); with the filter its own ``filter_status`` and
    ``filter_correction_mps``; ``invalid_state`` when the episode ended on one.

    *State* (:meth:`state`): every controlled point, (N, 2) m, float32.
    """

    metadata: dict[str, Any] = {
        "name": "covcomm_coverage_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 100,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | os.PathLike[str] | Scenario = "paper-fast",
        *,
        world: str = "mujoco",
        safety_filter: bool = False,
        max_neighbours: int | None = None,
        normalize_reward: bool = True,
        render_mode: str | None = None,
        render_size: tuple[int, int] = RENDER_SIZE,
    ) -> None:
        self.env = CoverageEnv(
            scenario,
            world=world,
            safety_filter=safety_filter,
            max_neighbours=max_neighbours,
            normalize_reward=normalize_reward,
            render_mode=render_mode,
            render_size=render_size,
        )
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.env.metadata["render_fps"]}
        n = self.env.n_robots
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        a = np.float32(self.env.speed_mps)
        self.observation_spaces = {
            agent: self.env.observer.agent_space() for agent in self.possible_agents
        }
        self.action_spaces = {
            agent: spaces.Box(-a, a, shape=(2,), dtype=np.float32) for agent in self.possible_agents
        }
        self.state_space = spaces.Box(
            self.env.observation_space["position"].low,
            self.env.observation_space["position"].high,
            dtype=np.float32,
        )

    @property
    def sim(self) -> Simulation:
        """The episode's :class:`~covcomm.Simulation`."""
        return self.env.sim

    def observation_space(self, agent: str) -> spaces.Dict:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        """Start an episode (seeded as :meth:`CoverageEnv.reset`)."""
        team, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        obs = {a: LocalObservation.agent(team, i) for i, a in enumerate(self.agents)}
        return obs, {a: dict(info) for a in self.agents}

    def step(
        self, actions: dict[str, np.ndarray]
    ) -> tuple[
        dict[str, dict[str, np.ndarray]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """One control period under every live agent's command."""
        if not self.agents:
            raise RuntimeError("no live agents: call reset()")
        u = np.zeros((self.env.n_robots, 2))
        for agent, action in actions.items():
            i = self._index.get(agent)
            if i is None:
                raise ValueError(f"unknown agent {agent!r} (agents are {self.possible_agents})")
            a = np.asarray(action, dtype=float)
            if a.shape != (2,):
                raise ValueError(f"action of {agent} must be (2,), got shape {a.shape}")
            u[i] = a
        t = self.env.transition(clip_velocities(u, self.env.speed_mps, self.env.n_robots))
        info, filtered = t.info, t.filtered
        agents = self.agents
        own = _own_contacts(t.record.world.contacts, self.env.n_robots)
        shared = {k: v for k, v in info.items() if not isinstance(v, np.ndarray)}
        infos: dict[str, dict[str, Any]] = {}
        for agent in agents:
            i = self._index[agent]
            entry = dict(shared)
            entry["velocity"] = info["velocities"][i].copy()
            entry["own_contacts"] = int(own[i])
            if filtered is not None:
                entry["filter_status"] = int(filtered.status[i])
                entry["filter_correction_mps"] = float(filtered.correction_mps[i])
            infos[agent] = entry
        obs = {a: LocalObservation.agent(t.observation, self._index[a]) for a in agents}
        rewards = dict.fromkeys(agents, t.reward)
        terms = dict.fromkeys(agents, t.terminated)
        truncs = dict.fromkeys(agents, t.truncated)
        if t.terminated or t.truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        """Every controlled point now, (N, 2) m."""
        return self.env.sim.world.positions().astype(np.float32)

    def render(self) -> np.ndarray | None:
        """The team seen from above, (H, W, 3) uint8 (``render_mode="rgb_array"``; see
        :meth:`CoverageEnv.render`), else None."""
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def _own_contacts(contacts: tuple[ContactEvent, ...], n_robots: int) -> np.ndarray:
    """(N,) contact events of the step involving each robot (both robots of a robot pair)."""
    count = np.zeros(n_robots, dtype=np.int64)
    for c in contacts:
        count[c.robot] += 1
        if c.kind == ContactKind.ROBOT_ROBOT:
            count[c.other_index] += 1
    return count
