"""Gymnasium and PettingZoo environments over :class:`covcomm.Simulation`.

- :class:`CoverageEnv` — the team as one Gymnasium ``Env`` (action (N, 2) m/s);
- :class:`CoverageParallelEnv` — one PettingZoo agent ``robot_i`` per robot (action (2,) m/s);
- :class:`LocalObservation` — what each robot knows locally, and its spaces.

Importing this package registers ``covcomm/Coverage-v0``::

    import gymnasium
    import covcomm.envs

    env = gymnasium.make("covcomm/Coverage-v0", scenario="paper-fast", world="kinematic",
                         safety_filter=False)

Both take ``scenario``, ``world``, ``safety_filter`` (the paper's QP as a filter on the
command: :class:`covcomm.safety_filter.SafetyFilter`), ``max_neighbours``,
``normalize_reward``, ``render_mode`` (None or ``"rgb_array"``: ``render()`` returns an
(H, W, 3) uint8 frame of ``render_size``, default :data:`RENDER_SIZE` = (480, 480) as (W, H))
and ``render_size``; ``env.unwrapped.sim`` is the episode's Simulation and
``env.spec.max_episode_steps`` the scenario's ``run.duration_s`` in control steps.
"""

from __future__ import annotations

import gymnasium

from covcomm.envs.coverage import RENDER_SIZE, CoverageEnv, Transition, clip_velocities
from covcomm.envs.observation import LocalObservation
from covcomm.envs.parallel import CoverageParallelEnv

__all__ = [
    "ENV_ID",
    "RENDER_SIZE",
    "CoverageEnv",
    "CoverageParallelEnv",
    "LocalObservation",
    "Transition",
    "clip_velocities",
]

#: The Gymnasium id registered on import.
ENV_ID = "covcomm/Coverage-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="covcomm.envs.coverage:CoverageEnv")
