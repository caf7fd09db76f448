"""The Gymnasium environment with the paper's QP as a safety filter between a policy and the
world.

A random policy (every robot at full speed in a direction drawn anew each step) drives the
team for 3 s in the kinematic world, with and without ``safety_filter``. The filter replaces
each command by the closest one that keeps the robot in its safe cell F_i, out of the AP
keep-outs, within α and the trust region, and keeps the routing constraints; so the points stay
2ρ apart. Routes start from λ = 0, so every c_i < 0 at first and the filter holds every robot
still for the first steps (reward 0), as Algorithm 1 does.

    python examples/gym_safety_filter.py
"""

from __future__ import annotations

import gymnasium
import numpy as np

import covcomm.envs  # noqa: F401 - registers covcomm/Coverage-v0

for safety_filter in (True, False):
    env = gymnasium.make(
        "covcomm/Coverage-v0", scenario="guarded-fast", world="kinematic",
        safety_filter=safety_filter, max_episode_steps=300,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    two_rho = 2 * env.unwrapped.sim.scenario.motion.safety_margin_m
    alpha = env.unwrapped.speed_mps
    closest, contacts, gained, held = np.inf, 0, 0.0, 0
    while True:
        angle = rng.uniform(0, 2 * np.pi, 14)
        action = (alpha * np.column_stack([np.cos(angle), np.sin(angle)])).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        closest = min(closest, info["min_point_separation_m"])
        contacts += info["contacts"]
        gained += reward
        if safety_filter and (info["filter_status"] == 0).all():
            held += 1  # every robot held: c_i < 0 while routes are built
        if terminated or truncated:
            break
    how = "with the filter   " if safety_filter else "without the filter"
    print(f"{how}: closest points {closest / two_rho:.3f}·2ρ, {contacts} contact events, "
          f"ΔH/∫φ {gained:+.4f}, t = {info['t_s']:.2f} s"
          + (f", all robots held for the first {held} steps" if safety_filter else ""))  # fmt: skip
    env.close()
