"""Routing layer: convergence of both dual step rules and the cost of one iteration.

Run ``python benchmarks/bench_routing.py`` (``--quick`` for a smoke run). Prints tables and
writes ``benchmarks/results/routing.json``.

*Convergence* (static networks, λ₀ = 0, w = 1, m = 0): the iteration count after which
max|T − T*| ≤ 1e-4 and min c_i ≥ −1e-5 hold for every later iteration up to the cap, T* from
`covcomm.routing.solve_reference`; "—" = not within the cap. Configurations: the paper start
(two 7-robot rings of radius 0.2 around the APs), the same robots moved half-way and all the
way to the unconstrained coverage optimum (Lloyd iteration of eq. 27; still feasible),
random connected feasible networks of 14 robots (paper arena and APs) and of 50 robots
(scaled family), and an infeasible network (one robot out of range of everybody), run for
10 000 iterations to check that λ stays finite.

*Timing*: one call of ``DualRouter(iterations=1).step`` (primal, constraint, dual, result),
median over repeats, on the scaled family: arena side 2·sqrt(N/14), one AP per 7 robots on a
grid, robots either on 7-robot rings around the APs ("rings") or grown at random within
0.15–0.45 m of an existing node ("random"; connected by construction), with the λ of a
converged run ("typical") and with large random λ ~ U(0, 100), so that the water-filling
runs and most robots' Σ_j T_ij ≤ 1 binds ("water-filling", the slow path; the fraction of
robots whose sum binds is printed). Rates come from a grid quadrature of eq. 5 with the
paper's density φ (nearest-robot cells), as in the tests. The N = 14 rows use the paper's
arena and APs; the paper start is the "rings" row.
"""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ap_grid, median_time, write_json  # noqa: E402

from covcomm.channel import Channel, links  # noqa: E402
from covcomm.density import paper_density  # noqa: E402
from covcomm.routing import (  # noqa: E402
    DualRouter,
    ReferenceStatus,
    curvature,
    solve_reference,
)

PAPER_APS = np.array([[0.6, 1.0], [1.4, 1.0]])
CHANNEL = Channel(0.3, 0.6)
FIXED_STEPS = (0.1, 0.25, 0.5, 1.0)
SCALED_STEPS = (0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)
TOL_T, TOL_C = 1e-4, 1e-5


# ---------------------------------------------------------------- configurations and rates


def _grid(side: float, cells: int) -> tuple[np.ndarray, float]:
    h = side / cells
    g = (np.arange(cells) + 0.5) * h
    return np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2), h * h


def grid_rates(x: np.ndarray, side: float = 2.0, cells: int = 200) -> np.ndarray:
    """r_i ≈ ∫_{V_i} exp(−‖q − x_i‖²) φ(q) dq on a cells × cells midpoint grid, (N,)."""
    q, da = _grid(side, cells)
    _, owner = cKDTree(x).query(q)
    f = np.exp(-np.sum((q - x[owner]) ** 2, axis=1)) * paper_density()(q) * da
    return np.bincount(owner, weights=f, minlength=x.shape[0])


def lloyd(x: np.ndarray, side: float = 2.0, cells: int = 100, iters: int = 60) -> np.ndarray:
    """Fixed point x_i = ∫_{V_i} q f φ / ∫_{V_i} f φ, the unconstrained coverage optimum."""
    q, _ = _grid(side, cells)
    phi = paper_density()(q)
    x = x.copy()
    for _ in range(iters):
        _, owner = cKDTree(x).query(q)
        f = np.exp(-np.sum((q - x[owner]) ** 2, axis=1)) * phi
        m = np.bincount(owner, weights=f, minlength=x.shape[0])
        x = np.stack([np.bincount(owner, f * q[:, a], x.shape[0]) for a in (0, 1)], 1) / m[:, None]
    return x


def rings(aps: np.ndarray, n: int, radius: float = 0.2) -> np.ndarray:
    ang = 2.0 * np.pi * np.arange(7) / 7
    ring = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return (aps[:, None, :] + ring[None]).reshape(-1, 2)[:n]


def family(n: int) -> tuple[float, np.ndarray]:
    """Scaled family: side 2·sqrt(N/14) m, ceil(N/7) APs on a grid."""
    side = 2.0 * np.sqrt(n / 14.0)
    return side, ap_grid(int(np.ceil(n / 7)), side)


def random_connected(
    n: int, aps: np.ndarray, side: float, rng: np.random.Generator, sep: float = 0.12
) -> np.ndarray:
    """Grow robots one by one 0.15–0.45 m from a random existing node (AP or robot)."""
    nodes = [p for p in aps]
    x: list[np.ndarray] = []
    while len(x) < n:
        base = nodes[rng.integers(len(nodes))]
        ang, rad = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(0.15, 0.45)
        p = base + rad * np.array([np.cos(ang), np.sin(ang)])
        if not (0.05 < p[0] < side - 0.05 and 0.05 < p[1] < side - 0.05):
            continue
        if np.min(np.linalg.norm(np.asarray(nodes) - p, axis=1)) < sep:
            continue
        x.append(p)
        nodes.append(p)
    return np.asarray(x)


def convergence_cases(n_seeds: int) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    start = rings(PAPER_APS, 14)
    opt = lloyd(start)
    cases = [
        ("paper start", start, PAPER_APS, 2.0),
        ("half-spread", 0.5 * (start + opt), PAPER_APS, 2.0),
        ("spread (coverage optimum)", opt, PAPER_APS, 2.0),
    ]
    for size in (14, 50):
        side, aps = (2.0, PAPER_APS) if size == 14 else family(size)
        found, seed = 0, 0
        while found < n_seeds:
            x = random_connected(size, aps, side, np.random.default_rng(seed))
            seed += 1
            lk = links(x, aps, CHANNEL)
            if solve_reference(lk, grid_rates(x, side)).status is ReferenceStatus.OPTIMAL:
                cases.append((f"random {size} (seed {seed - 1})", x, aps, side))
                found += 1
    return cases


# ---------------------------------------------------------------- measurements


def iterations_to_converge(lk, rates, t_star, router: DualRouter, cap: int) -> int | None:
    lam = np.zeros(lk.n_robots)
    since = None
    for k in range(cap):
        res = router.step(lk, rates, lam)
        lam = res.lam
        ok = np.abs(res.T - t_star).max() <= TOL_T and res.c.min() >= -TOL_C
        if ok and since is None:
            since = k + 1
        elif not ok:
            since = None
    return since


def convergence(n_seeds: int, cap: int) -> list[dict]:
    rows = []
    for name, x, aps, side in convergence_cases(n_seeds):
        lk = links(x, aps, CHANNEL)
        rates = grid_rates(x, side)
        ref = solve_reference(lk, rates)
        h = curvature(lk)
        row = {
            "case": name,
            "n_robots": lk.n_robots,
            "n_links": lk.n_links,
            "total_rate": float(rates.sum()),
            "h_min": float(h.min()),
            "h_max": float(h.max()),
            "lam_star_max": float(ref.lam.max()),
            "fixed": {},
            "scaled": {},
        }
        for rule, steps in (("fixed", FIXED_STEPS), ("scaled", SCALED_STEPS)):
            for s in steps:
                router = DualRouter(rule=rule, step_size=s)
                row[rule][str(s)] = iterations_to_converge(lk, rates, ref.T, router, cap)
        rows.append(row)
        print(_conv_line(row), flush=True)
    return rows


def infeasible_run(iterations: int) -> dict:
    x = np.vstack([rings(PAPER_APS, 14), [[1.0, 1.95]]])  # robot 14 out of range of all
    lk = links(x, PAPER_APS, CHANNEL)
    rates = grid_rates(x)
    ref = solve_reference(lk, rates)
    out = {"status": ref.status.value, "unroutable": list(ref.unroutable), "message": ref.message}
    for rule, s in (("fixed", 0.25), ("scaled", DualRouter().step_size)):
        router = DualRouter(rule=rule, step_size=s)
        lam = np.zeros(lk.n_robots)
        finite = True
        for _ in range(iterations):
            res = router.step(lk, rates, lam)
            lam = res.lam
            finite &= bool(np.isfinite(res.T).all() and np.isfinite(lam).all())
        out[rule] = {
            "finite": finite,
            "lam_max": float(lam.max()),
            "min_c_others": float(np.delete(res.c, ref.unroutable).min()),
        }
    return out


def timing(sizes: tuple[int, ...], repeat: int) -> list[dict]:
    rows = []
    router = DualRouter(iterations=1)
    for n in sizes:
        side, aps = family(n)
        if n == 14:
            side, aps = 2.0, PAPER_APS
        for layout in ("rings", "random"):
            if layout == "rings":
                x = rings(aps, n)
            else:
                x = random_connected(n, aps, side, np.random.default_rng(0))
            lk = links(x, aps, CHANNEL)
            rates = grid_rates(x, side, cells=max(200, int(100 * side)))
            lam = np.zeros(n)
            for _ in range(300):
                lam = router.step(lk, rates, lam).lam
            heavy = np.random.default_rng(1).uniform(0.0, 100.0, n)
            t_heavy = router.step(lk, rates, heavy).T
            binding = np.bincount(lk.src, t_heavy, n) > 1.0 - 1e-12
            number = max(10, int(20000 / n))
            rows.append(
                {
                    "n_robots": n,
                    "layout": layout,
                    "n_links": lk.n_links,
                    "binding_fraction_water_filling": float(binding.mean()),
                    "typical_us": 1e6
                    * median_time(
                        partial(router.step, lk, rates, lam), repeat=repeat, number=number, warmup=0
                    ),
                    "water_filling_us": 1e6
                    * median_time(
                        partial(router.step, lk, rates, heavy),
                        repeat=repeat,
                        number=number,
                        warmup=0,
                    ),
                    "links_us": 1e6
                    * median_time(
                        partial(links, x, aps, CHANNEL),
                        repeat=repeat,
                        number=max(3, number // 10),
                        warmup=0,
                    ),
                }
            )
            r = rows[-1]
            print(
                f"{n:6d} {layout:7s} {r['n_links']:7d} {r['typical_us']:12.1f} "
                f"{r['water_filling_us']:14.1f} {r['links_us']:12.1f} "
                f"{r['binding_fraction_water_filling']:8.2f}",
                flush=True,
            )
    return rows


def _conv_line(row: dict) -> str:
    def fmt(v: int | None) -> str:
        return "—" if v is None else str(v)

    fixed = " ".join(f"{fmt(row['fixed'][str(s)]):>6s}" for s in FIXED_STEPS)
    scaled = " ".join(f"{fmt(row['scaled'][str(s)]):>6s}" for s in SCALED_STEPS)
    return f"{row['case']:28s} h {row['h_min']:5.2f}–{row['h_max']:4.2f} | {fixed} | {scaled}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer cases and repeats")
    args = parser.parse_args()
    n_seeds, cap, repeat = (1, 1500, 3) if args.quick else (5, 5000, 15)
    sizes = (14, 1000) if args.quick else (14, 100, 1000, 3000)

    print("iterations to max|T−T*| ≤ 1e-4 and min c ≥ −1e-5 (cap", cap, ")")
    print(f"{'case':28s} {'h range':13s} | fixed ε = {FIXED_STEPS} | scaled η = {SCALED_STEPS}")
    conv = convergence(n_seeds, cap)
    print("\ninfeasible network (robot 14 out of range), 10 000 iterations:")
    infeasible = infeasible_run(10000)
    print(json.dumps(infeasible, indent=1))
    print(
        f"\n{'N':>6s} {'layout':7s} {'links':>7s} {'typical µs':>12s} {'water-fill µs':>14s}"
        f" {'links() µs':>12s}"
    )
    times = timing(sizes, repeat)
    out = {
        "criteria": {"max_abs_T": TOL_T, "min_c": -TOL_C, "cap": cap},
        "convergence": conv,
        "infeasible": infeasible,
        "timing": times,
        "default": {"rule": DualRouter().rule.value, "step_size": DualRouter().step_size},
    }
    print(f"\nwrote {write_json('routing', out)}")


if __name__ == "__main__":
    main()
