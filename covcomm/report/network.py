"""``network.png`` (paper Fig. 2): robots, access points and links over φ at three instants."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from covcomm.channel import links
from covcomm.report.data import RunData
from covcomm.report.layout import figure
from covcomm.report.omissions import Unavailable
from covcomm.scenario import Scenario

__all__ = ["draw_network"]


def _nodes_and_links(
    run: RunData, scenario: Scenario, k: int, final: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected links at row k: (L, 2) node pairs, (L,) weights in [0, 1], nodes (N+K, 2).

    The final snapshot weighs links by T_ij R_ij from ``routing_final`` (T at the last row;
    flows i→j and j→i added); the others, for which T is not logged, by R_ij for every pair
    within u. The pairs come from :func:`covcomm.channel.links` (a k-d tree for large teams),
    so a 10 000-robot figure never holds an (N + K)² table; sorted by (i, j), i < j.
    """
    x = np.asarray(run.series["positions"][k], dtype=float)
    aps = np.asarray(run.series["access_points"], dtype=float).reshape(-1, 2)
    nodes = np.concatenate([x, aps])
    n, m = x.shape[0], nodes.shape[0]
    # Robots without a finite position (a run that failed) have no links.
    robot = np.flatnonzero(np.isfinite(x).all(axis=1))
    lk = links(x[robot], aps, scenario.channel())  # robot–robot both ways, robot → AP
    node = np.concatenate([robot, n + np.arange(aps.shape[0])])  # link index → node index
    src, dst = node[lk.src], node[lk.dst]
    if final:
        flow = lk.reliability * _routing_at(run, src, dst, m)
    else:
        flow = lk.reliability  # R_ij = R_ji: either direction's is the pair's
    lo, hi = np.minimum(src, dst), np.maximum(src, dst)
    key, inverse = np.unique(lo * m + hi, return_inverse=True)
    if final:
        w = np.bincount(inverse, weights=flow, minlength=key.size)
    else:
        w = np.zeros(key.size)
        np.maximum.at(w, inverse, flow)
    keep = w > 1e-6
    pairs = np.stack([key[keep] // m, key[keep] % m], axis=1)
    return pairs, w[keep], nodes


def _routing_at(run: RunData, src: np.ndarray, dst: np.ndarray, m: int) -> np.ndarray:
    """T_ij of the final routing at the links (src, dst), 0 where it routes nothing."""
    if "routing_final" in run.series:
        return np.asarray(run.series["routing_final"], dtype=float)[src, dst]
    # large teams: COO triplets
    at = np.asarray(run.series["routing_final_src"], dtype=np.int64) * m
    at += np.asarray(run.series["routing_final_dst"], dtype=np.int64)
    value = np.asarray(run.series["routing_final_T"], dtype=float)
    order = np.argsort(at, kind="stable")
    at, value = at[order], value[order]
    if at.size == 0:
        return np.zeros(src.size)
    want = src.astype(np.int64) * m + dst
    pos = np.minimum(np.searchsorted(at, want), at.size - 1)
    return np.where(at[pos] == want, value[pos], 0.0)


def _density_image(scenario: Scenario, res: int = 160) -> tuple[np.ma.MaskedArray, list[float]]:
    arena = scenario.arena()
    lo, hi = arena.vertices.min(axis=0), arena.vertices.max(axis=0)
    xs = np.linspace(lo[0], hi[0], res)
    ys = np.linspace(lo[1], hi[1], res)
    q = np.stack(np.meshgrid(xs, ys), axis=-1)  # (res, res, 2), row = y
    grid = scenario.density()(q.reshape(-1, 2)).reshape(res, res)
    inside = arena.contains(q.reshape(-1, 2)).reshape(res, res)
    return np.ma.masked_where(~inside, grid), [lo[0], hi[0], lo[1], hi[1]]


def _draw(
    ax: Axes,
    run: RunData,
    scenario: Scenario,
    k: int,
    final: bool,
    image: tuple[np.ma.MaskedArray, list[float]],
) -> None:
    arena = scenario.arena().vertices
    pairs, w, nodes = _nodes_and_links(run, scenario, k, final)
    n = run.n_robots
    grid, extent = image
    ax.imshow(grid, origin="lower", extent=extent, cmap="YlOrBr", alpha=0.9, zorder=0)
    closed = np.vstack([arena, arena[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color="0.2", lw=2.0, zorder=1)
    # Sizes shrink with the team so 400 robots stay separate dots; widths on an absolute
    # scale (T_ij R_ij and R_ij are both in [0, 1]), so the panels compare.
    shrink = min(1.0, float(np.sqrt(30.0 / max(n, 1))))
    lw_max, alpha = (4.0 * shrink, 0.9) if final else (2.5 * shrink, 0.55)
    segments = nodes[pairs] if len(pairs) else np.zeros((0, 2, 2))
    ax.add_collection(
        LineCollection(
            segments,
            colors="tab:green",
            linewidths=0.3 + lw_max * np.minimum(w, 1.0),
            alpha=alpha,
            capstyle="round",
            zorder=2,
        ),
        autolim=False,
    )
    ax.scatter(nodes[:n, 0], nodes[:n, 1], s=18 * shrink**2, color="black", zorder=4, lw=0)
    k_ap = nodes.shape[0] - n
    ap_size = 70 * min(1.0, float(np.sqrt(8.0 / max(k_ap, 1))))
    ax.scatter(
        nodes[n:, 0],
        nodes[n:, 1],
        s=ap_size,
        marker="D",
        color="tab:blue",
        edgecolor="white",
        lw=0.8 * shrink + 0.2,
        zorder=5,
    )
    lo, hi = arena.min(axis=0), arena.max(axis=0)
    pad = 0.03 * float(np.max(hi - lo))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    t = float(run.series["t"][k])
    has_t = final and any(key in run.series for key in ("routing_final", "routing_final_T"))
    weight = r"$T_{ij}R_{ij}$ (final routing)" if has_t else r"$R_{ij}$ (all pairs within u)"
    ax.set_title(f"t = {t:.2f} s — link width ∝ {weight}", fontsize=9)


def draw_network(run: RunData) -> Figure:
    """Robots (dots), APs (rhombuses) and links over φ at t_0, the middle row and the last.

    Needs ``positions``, ``access_points`` and ``scenario.toml`` (arena, φ, channel).
    """
    reason = run.lacks("positions", "access_points")
    if reason is not None:
        raise Unavailable(reason)
    if run.scenario is None:
        raise Unavailable(f"{run.scenario_problem} (the arena, φ and the channel come from it)")
    scenario = run.scenario
    s = run.rows
    final_ok = "routing_final" in run.series or "routing_final_T" in run.series
    ks = sorted({0, s // 2, s - 1})
    fig = figure(4.2 * len(ks) + 1.0, 5.0)
    axes = fig.subplots(1, len(ks), squeeze=False)[0]
    image = _density_image(scenario)
    for ax, k in zip(axes, ks, strict=True):
        _draw(ax, run, scenario, k, final=(k == s - 1 and final_ok), image=image)
    fig.colorbar(
        axes[-1].images[0], ax=list(axes), shrink=0.8, label=r"event density $\phi$ [1/m²]"
    )
    handles = [
        Line2D([], [], marker="o", ls="", color="black", label=f"robot ({run.n_robots})"),
        Line2D([], [], marker="D", ls="", color="tab:blue", label="access point"),
        Line2D([], [], color="tab:green", lw=2, label="link"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(run.title("network evolution (cf. paper Fig. 2)"))
    return fig
