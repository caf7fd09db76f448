"""The braking reserve's capacity rows (`covcomm.teams.robust`, mechanism 4), now and at REV.

Run ``python benchmarks/bench_capacity.py [REV]`` (default ``bc7dc8e``, the single-link form
before the path capacity; ``--quick`` for a smoke run). Writes
``benchmarks/results/capacity.json`` (``--out FILE.json`` elsewhere).

States: random teams of N robots in a square of side 2·sqrt(N/14) m with one AP per 14 robots,
routes drawn with Σ_j T_ij ≤ 1, the channel of the paper scenario. `capacity_rows` at REV is
loaded from git under a private name and timed in the same process; medians of 50 calls.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import median_time, provenance, source_at, write_json  # noqa: E402

from covcomm.channel import links  # noqa: E402
from covcomm.routing import constraint  # noqa: E402
from covcomm.scenario import load_scenario  # noqa: E402
from covcomm.teams.robust import capacity_rows  # noqa: E402


def _at(rev: str):
    """``capacity_rows`` (and ``can_take``, which it called) of revision ``rev``, alone: the
    module itself registers a controller and cannot be loaded twice."""
    text = source_at(rev, "covcomm/teams/robust.py")
    ns = {"np": np, "constraint": constraint}
    for name in ("can_take", "capacity_rows"):
        start = text.index(f"\ndef {name}(")
        end = min(
            i for i in (text.find("\ndef ", start + 1), text.find("\nclass ", start + 1)) if i > 0
        )
        code = "from __future__ import annotations\n" + text[start:end]
        exec(compile(code, f"<{rev}:covcomm/teams/robust.py:{name}>", "exec"), ns)
    return ns["capacity_rows"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", nargs="?", default="bc7dc8e")
    parser.add_argument("--sizes", type=int, nargs="+", default=[14, 28, 55])
    parser.add_argument("--repeat", type=int, default=50)
    parser.add_argument("--quick", action="store_true", help="N = 14 only, 5 calls")
    parser.add_argument("--out", default="capacity", help="results name or FILE.json")
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.repeat = [14], 5
    before = _at(args.rev)
    scenario = load_scenario("robust-fast")
    channel, margin = scenario.channel(), scenario.routing.margin
    rows = []
    for n in args.sizes:
        rng = np.random.default_rng(n)
        side = 2.0 * np.sqrt(n / 14)
        x = rng.uniform(0.0, side, (n, 2))
        ap = rng.uniform(0.0, side, (max(1, n // 14), 2))
        lk = links(x, ap, channel)
        T = rng.uniform(0.0, 1.0, lk.n_links)
        T /= np.maximum(1.0, np.bincount(lk.src, T, n))[lk.src]
        rates, grad = np.full(n, 0.03), np.zeros((n, 2))
        args_ = (lk, T, rates, grad)
        now = median_time(
            lambda a=args_: capacity_rows(*a, margin=margin, rounds=5), repeat=args.repeat
        )
        then = median_time(lambda a=args_: before(*a, margin=margin), repeat=args.repeat)
        rows.append(
            {
                "n_robots": n,
                "links": int(lk.n_links),
                "now_ms": now * 1e3,
                "before_ms": then * 1e3,
                "ratio": now / then,
            }
        )
        print(
            f"N = {n:3d} ({lk.n_links:4d} links): {now * 1e3:.2f} ms, {args.rev} "
            f"{then * 1e3:.2f} ms, ratio {now / then:.2f}",
            flush=True,
        )
    path = write_json(args.out, {"baseline": args.rev, "rows": rows, **provenance()})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
