"""Figures of a finished run, reproducing the paper's Fig. 2–7 (section 6).

:func:`make_figures` reads a run directory (``timeseries.npz``, ``summary.json``,
``scenario.toml``; see README) and writes PNGs:

=================  ==========================================================================
``network.png``    Fig. 2: robots, APs (rhombuses) and links over φ at start, middle, end
``constraint.png`` Fig. 3: c_i = r_out − r_in vs time, all robots
``rates.png``      Fig. 4: r_i vs time and the mean rate per robot (bars)
``multipliers.png`` Fig. 5: λ_i vs time
``coverage.png``   Fig. 6: H vs time with ∫_A φ dashed
``stationary.png`` Fig. 7: fraction of time each robot was stationary
``safety.png``     MuJoCo runs only: min point separation vs 2ρ, max point speed vs α
=================  ==========================================================================

Given several run directories (e.g. ``paper-slow`` and ``paper-fast``) it writes overlays
instead: ``coverage.png`` (one line per run), ``constraint.png`` (one panel per run) and
``stationary.png`` (grouped bars).

Rendering is headless (matplotlib's Agg canvas through the object-oriented ``Figure`` API;
pyplot is never imported).
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.path import Path as MplPath

from covcomm.channel import Channel
from covcomm.density import GaussianMixture

__all__ = ["RunData", "load_run", "make_figures"]

DPI = 120
_REQUIRED = (
    "t",
    "positions",
    "moving",
    "coverage",
    "rates",
    "constraint",
    "multipliers",
    "access_points",
    "phi_mass",
)
_MUJOCO_KEYS = ("point_speed",)


@dataclass(frozen=True, eq=False)
class RunData:
    """One run directory, loaded.

    Attributes
    ----------
    path : Path
        The run directory.
    name : str
        Scenario name (``scenario.toml`` ``name``, else ``summary.json`` ``scenario``, else
        the directory name).
    world : str
        ``"kinematic"`` or ``"mujoco"``.
    series : dict of str → ndarray
        The arrays of ``timeseries.npz`` (see ``covcomm.run``).
    scenario : dict
        Parsed ``scenario.toml`` (empty if absent).
    summary : dict
        Parsed ``summary.json`` (empty if absent).
    """

    path: Path
    name: str
    world: str
    series: dict[str, np.ndarray]
    scenario: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """``name (world)``, for titles and legends."""
        return f"{self.name} ({self.world})"

    @property
    def is_mujoco(self) -> bool:
        return self.world == "mujoco"

    @property
    def n_robots(self) -> int:
        return int(self.series["positions"].shape[1])

    def section(self, name: str) -> dict[str, Any]:
        value = self.scenario.get(name, {})
        return value if isinstance(value, dict) else {}

    def stationary_fraction(self) -> np.ndarray:
        """(N,) fraction of the run each robot was stationary.

        ``summary.json``'s ``stationary_fraction`` (counted on every control step) when it
        has N entries, else 1 − mean(moving) over the logged steps.
        """
        value = self.summary.get("stationary_fraction")
        if isinstance(value, list) and len(value) == self.n_robots:
            return np.asarray(value, dtype=float)
        return 1.0 - np.asarray(self.series["moving"], dtype=float).mean(axis=0)


def load_run(run_dir: str | Path) -> RunData:
    """Load a run directory.

    Raises
    ------
    ValueError
        If ``run_dir`` has no ``timeseries.npz``, or it lacks a required array, or the
        arrays' shapes disagree.
    """
    path = Path(run_dir)
    npz_path = path / "timeseries.npz"
    if not npz_path.is_file():
        raise ValueError(f"run directory {path} has no timeseries.npz (looked for {npz_path})")
    with np.load(npz_path, allow_pickle=False) as npz:
        series = {k: np.asarray(npz[k]) for k in npz.files}
    missing = [k for k in _REQUIRED if k not in series]
    if missing:
        raise ValueError(f"{npz_path} lacks arrays {missing}")
    s, n = series["t"].shape[0], series["positions"].shape[1]
    for key in ("positions", "moving", "coverage", "rates", "constraint", "multipliers"):
        if series[key].shape[0] != s or (series[key].ndim > 1 and series[key].shape[1] != n):
            raise ValueError(
                f"{npz_path}: {key} has shape {series[key].shape}, expected ({s}, {n}, ...)"
            )
    if s == 0:
        raise ValueError(f"{npz_path} holds no logged steps (t is empty)")

    scenario: dict[str, Any] = {}
    toml_path = path / "scenario.toml"
    if toml_path.is_file():
        with toml_path.open("rb") as fh:
            scenario = tomllib.load(fh)
    summary: dict[str, Any] = {}
    json_path = path / "summary.json"
    if json_path.is_file():
        summary = json.loads(json_path.read_text())
    name = str(scenario.get("name") or summary.get("scenario") or path.name)
    world = str(summary.get("world") or "")
    if world not in ("kinematic", "mujoco"):
        world = "mujoco" if all(k in series for k in _MUJOCO_KEYS) else "kinematic"
    return RunData(path, name, world, series, scenario, summary)


# ---------------------------------------------------------------------- helpers
def _robot_colors(n: int) -> np.ndarray:
    from matplotlib import colormaps

    cmap = colormaps["tab20"] if n > 10 else colormaps["tab10"]
    return cmap(np.arange(n) % cmap.N)


def _title(runs: Sequence[RunData]) -> str:
    return runs[0].label if len(runs) == 1 else " vs ".join(r.label for r in runs)


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _per_robot_lines(ax: Axes, t: np.ndarray, y: np.ndarray, *, legend: bool = True) -> None:
    n = y.shape[1]
    colors = _robot_colors(n)
    for i in range(n):
        ax.plot(t, y[:, i], color=colors[i], lw=1.0, label=str(i))
    if legend:
        ax.legend(
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            fontsize=7,
            ncol=1 if n <= 16 else 2,
            frameon=False,
            title="robot",
            title_fontsize=8,
            handlelength=1.2,
        )


def _arena(run: RunData) -> np.ndarray:
    v = run.section("arena").get("vertices")
    if v is None:
        p = run.series["positions"].reshape(-1, 2)
        lo, hi = p.min(axis=0), p.max(axis=0)
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return np.asarray(v, dtype=float)


def _density(run: RunData) -> GaussianMixture | None:
    d = run.section("density")
    if not d:
        return None
    return GaussianMixture(
        weights=d["weights"],
        means=d["means"],
        covariances=d["covariances"],
        scale=float(d.get("scale", 1.0)),
        normalized=bool(d.get("normalized", False)),
    )


def _channel(run: RunData) -> Channel:
    c = run.section("channel")
    return Channel(float(c.get("inner_m", 0.3)), float(c.get("outer_m", 0.6)))


def _phi_mass(run: RunData) -> float:
    return float(np.asarray(run.series["phi_mass"]))


def _final_ratio(run: RunData) -> float:
    return float(run.series["coverage"][-1]) / _phi_mass(run)


def _alpha(run: RunData) -> float | None:
    v = run.section("motion").get("speed_mps", run.summary.get("speed", {}).get("alpha_mps"))
    return None if v is None else float(v)


def _two_rho(run: RunData) -> float | None:
    rho = run.section("motion").get("safety_margin_m")
    if rho is not None:
        return 2.0 * float(rho)
    v = run.summary.get("safety", {}).get("two_rho_m")
    return None if v is None else float(v)


def _snapshot_links(run: RunData, k: int, final: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected links at logged step k: (L, 2) node pairs, (L,) widths weight, nodes (N+K, 2).

    The last snapshot weighs links by T_ij R_ij from ``routing_final`` (flows i→j and j→i
    added); earlier ones, for which T is not logged, by R_ij for every pair within u.
    """
    x = run.series["positions"][k]
    aps = np.asarray(run.series["access_points"], dtype=float).reshape(-1, 2)
    nodes = np.concatenate([x, aps])
    n, m = x.shape[0], nodes.shape[0]
    d = np.linalg.norm(nodes[:, None, :] - nodes[None, :, :], axis=-1)
    rel = _channel(run).reliability(d)
    rel[n:, n:] = 0.0  # AP–AP pairs carry nothing
    np.fill_diagonal(rel, 0.0)
    if final:
        t = np.zeros((m, m))
        if "routing_final" in run.series:
            t[:n, :] = np.asarray(run.series["routing_final"], dtype=float)
        elif "routing_final_T" in run.series:  # large teams: COO triplets (covcomm.run)
            src = np.asarray(run.series["routing_final_src"], dtype=int)
            dst = np.asarray(run.series["routing_final_dst"], dtype=int)
            t[src, dst] = run.series["routing_final_T"]
        w = t * rel
        w = w + w.T
    else:
        w = np.maximum(rel, rel.T)
    i, j = np.nonzero(np.triu(w > 1e-6, k=1))
    return np.stack([i, j], axis=1), w[i, j], nodes


def _draw_network(ax: Axes, run: RunData, k: int, final: bool, image: Any) -> None:
    arena = _arena(run)
    pairs, w, nodes = _snapshot_links(run, k, final)
    n = run.n_robots
    if image is not None:
        grid, extent = image
        ax.imshow(grid, origin="lower", extent=extent, cmap="YlOrBr", alpha=0.9, zorder=0)
    closed = np.vstack([arena, arena[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color="0.2", lw=2.0, zorder=1)
    # widths on an absolute scale (T_ij R_ij and R_ij are both in [0, 1]), so panels compare
    lw_max, alpha = (4.0, 0.9) if final else (2.5, 0.55)
    for (a, b), wi in zip(pairs, w, strict=True):
        ax.plot(
            nodes[[a, b], 0],
            nodes[[a, b], 1],
            color="tab:green",
            lw=0.3 + lw_max * min(float(wi), 1.0),
            alpha=alpha,
            solid_capstyle="round",
            zorder=2,
        )
    x = nodes[:n]
    ax.scatter(x[:, 0], x[:, 1], s=18, color="black", zorder=4, label="robots")
    ax.scatter(
        nodes[n:, 0],
        nodes[n:, 1],
        s=70,
        marker="D",
        color="tab:blue",
        edgecolor="white",
        zorder=5,
        label="APs",
    )
    lo, hi = arena.min(axis=0), arena.max(axis=0)
    pad = 0.03 * float(np.max(hi - lo))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    t = float(run.series["t"][k])
    weight = r"$T_{ij}R_{ij}$ (final routing)" if final else r"$R_{ij}$ (all pairs within u)"
    ax.set_title(f"t = {t:.1f} s — link width ∝ {weight}", fontsize=9)


def _density_image(run: RunData, res: int = 160) -> tuple[np.ndarray, list[float]] | None:
    phi = _density(run)
    if phi is None:
        return None
    arena = _arena(run)
    lo, hi = arena.min(axis=0), arena.max(axis=0)
    xs = np.linspace(lo[0], hi[0], res)
    ys = np.linspace(lo[1], hi[1], res)
    q = np.stack(np.meshgrid(xs, ys), axis=-1)  # (res, res, 2), row = y
    grid = phi(q)
    inside = MplPath(arena).contains_points(q.reshape(-1, 2), radius=1e-9).reshape(res, res)
    grid = np.ma.masked_where(~inside, grid)
    return grid, [lo[0], hi[0], lo[1], hi[1]]


# ---------------------------------------------------------------------- single-run figures
def _network(run: RunData, out: Path) -> Path:
    s = run.series["t"].shape[0]
    ks = sorted({0, s // 2, s - 1})
    fig = _figure(4.2 * len(ks) + 0.8, 4.6)
    axes = fig.subplots(1, len(ks), squeeze=False)[0]
    image = _density_image(run)
    for ax, k in zip(axes, ks, strict=True):
        _draw_network(ax, run, k, final=(k == s - 1), image=image)
    if image is not None:
        mappable = axes[-1].images[0]
        fig.colorbar(mappable, ax=list(axes), shrink=0.8, label=r"event density $\phi$ [1/m²]")
    handles = [
        Line2D([], [], marker="o", ls="", color="black", label="robot"),
        Line2D([], [], marker="D", ls="", color="tab:blue", label="access point"),
        Line2D([], [], color="tab:green", lw=2, label="link"),
    ]
    axes[0].legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.8)
    fig.suptitle(f"{run.label}: network evolution (cf. paper Fig. 2)")
    return _save(fig, out / "network.png")


def _time_series(
    run: RunData, key: str, out: Path, title: str, ylabel: str, zero_line: bool = False
) -> Path:
    fig = _figure(8.0, 4.2)
    ax = fig.subplots()
    t = run.series["t"]
    _per_robot_lines(ax, t, run.series[key])
    if zero_line:
        ax.axhline(0.0, color="black", ls="--", lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{run.label}: {title}")
    ax.grid(alpha=0.3)
    return _save(fig, out / f"{key}.png")


def _rates(run: RunData, out: Path) -> Path:
    fig = _figure(11.0, 4.2)
    ax_t, ax_b = fig.subplots(1, 2, width_ratios=[1.6, 1.0])
    t, r = run.series["t"], run.series["rates"]
    _per_robot_lines(ax_t, t, r, legend=False)
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel(r"rate $r_i = \int_{V_i} f\,\phi\,dq$")
    ax_t.set_title(r"rates $r_i$ vs time")
    ax_t.grid(alpha=0.3)
    n = r.shape[1]
    mean = r.mean(axis=0)
    ax_b.bar(np.arange(n), mean, color=_robot_colors(n), edgecolor="black", lw=0.5)
    ax_b.set_xticks(np.arange(n))
    ax_b.set_xlabel("robot i")
    ax_b.set_ylabel(r"time-averaged rate $\bar r_i$")
    ax_b.set_title("mean rate per robot (cf. paper Fig. 4)")
    ax_b.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{run.label}: information rates")
    return _save(fig, out / "rates.png")


def _coverage(runs: Sequence[RunData], out: Path) -> Path:
    fig = _figure(8.0, 4.2)
    ax = fig.subplots()
    colors = ["tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:cyan"]
    for idx, run in enumerate(runs):
        ax.plot(
            run.series["t"],
            run.series["coverage"],
            color=colors[idx % len(colors)],
            lw=1.8,
            label=f"{run.label}: final H/∫φ = {_final_ratio(run):.3f}",
        )
    masses = sorted({round(_phi_mass(r), 12) for r in runs})
    for mass in masses:
        ax.axhline(mass, color="tab:red", ls="--", lw=1.5, label=rf"$\int_A \phi$ = {mass:.4g}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"coverage $\mathcal{H}$")
    ax.set_title(f"{_title(runs)}\ncoverage objective (cf. paper Fig. 6)")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out / "coverage.png")


def _stationary(runs: Sequence[RunData], out: Path) -> Path:
    n = max(r.n_robots for r in runs)
    fig = _figure(min(12.0, max(7.5, 0.3 * n * len(runs) + 2.0)), 4.2)
    ax = fig.subplots()
    width = 0.8 / len(runs)
    colors = ["tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:cyan"]
    for idx, run in enumerate(runs):
        frac = 100.0 * run.stationary_fraction()
        x = np.arange(frac.size) + (idx - (len(runs) - 1) / 2) * width
        ax.bar(
            x,
            frac,
            width=width,
            color=colors[idx % len(colors)],
            edgecolor="black",
            lw=0.4,
            label=f"{run.label}, mean {frac.mean():.0f} %",
        )
    ax.set_xticks(np.arange(n))
    ax.set_xlabel("robot i")
    ax.set_ylabel("time stationary [%]")
    top = max(float(np.max(100.0 * r.stationary_fraction())) for r in runs)
    ax.set_ylim(0, min(105.0, max(10.0, 1.25 * top)))
    ax.set_title(f"{_title(runs)}\ntime each robot stood still (cf. paper Fig. 7)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, out / "stationary.png")


def _safety(run: RunData, out: Path) -> Path:
    fig = _figure(11.0, 4.2)
    ax_s, ax_v = fig.subplots(1, 2)
    t, p = run.series["t"], run.series["positions"]
    n = p.shape[1]
    if n > 1:
        d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
        d[:, np.arange(n), np.arange(n)] = np.inf
        sep = d.min(axis=(1, 2))
        ax_s.plot(t, sep, color="tab:blue", lw=1.5, label=r"$\min_{i \neq j} \|x_i - x_j\|$")
        k = int(np.argmin(sep))
        ax_s.plot(t[k], sep[k], "v", color="tab:blue")
        ax_s.annotate(
            f"min {sep[k]:.3f} m at t = {t[k]:.1f} s",
            (t[k], sep[k]),
            textcoords="offset points",
            xytext=(6, -12),
            fontsize=8,
        )
    two_rho = _two_rho(run)
    if two_rho is not None:
        ax_s.axhline(two_rho, color="tab:red", ls="--", lw=1.5, label=rf"$2\rho$ = {two_rho:.3g} m")
    ax_s.set_xlabel("t [s]")
    ax_s.set_ylabel("separation [m]")
    ax_s.set_title("closest pair of controlled points")
    ax_s.legend(loc="best", fontsize=8)
    ax_s.grid(alpha=0.3)

    vmax = run.series["point_speed"].max(axis=1)
    ax_v.plot(t, vmax, color="tab:blue", lw=1.0, label=r"$\max_i \|\dot p_i\|$ (point)")
    if "body_speed" in run.series:
        ax_v.plot(
            t,
            run.series["body_speed"].max(axis=1),
            color="tab:gray",
            lw=0.8,
            alpha=0.8,
            label="max chassis speed",
        )
    alpha = _alpha(run)
    if alpha is not None:
        ax_v.axhline(alpha, color="tab:red", ls="--", lw=1.5, label=rf"$\alpha$ = {alpha:.3g} m/s")
    ax_v.set_xlabel("t [s]")
    ax_v.set_ylabel("speed [m/s]")
    peak = float(vmax.max())
    ratio = f" = {peak / alpha:.2f} α" if alpha else ""
    ax_v.set_title(f"fastest robot (peak point speed {peak:.3f} m/s{ratio})", fontsize=10)
    ax_v.set_ylim(bottom=0.0)
    ax_v.legend(loc="best", fontsize=8)
    ax_v.grid(alpha=0.3)
    fig.suptitle(f"{run.label}: safety guarantees under rigid-body dynamics")
    return _save(fig, out / "safety.png")


def _constraint_panels(runs: Sequence[RunData], out: Path) -> Path:
    fig = _figure(5.0 * len(runs) + 1.2, 4.2)
    axes = fig.subplots(1, len(runs), sharey=True, squeeze=False)[0]
    for idx, (ax, run) in enumerate(zip(axes, runs, strict=True)):
        _per_robot_lines(ax, run.series["t"], run.series["constraint"], legend=idx == len(runs) - 1)
        ax.axhline(0.0, color="black", ls="--", lw=1.0)
        ax.set_xlabel("t [s]")
        ax.set_title(run.label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(r"$c_i = r_i^{out} - r_i^{in}$")
    fig.suptitle("communication constraint per robot (cf. paper Fig. 3)")
    return _save(fig, out / "constraint.png")


# ---------------------------------------------------------------------- entry point
def make_figures(run_dirs: Sequence[Path] | Path, out_dir: Path | None = None) -> list[Path]:
    """Write the figures of one run, or overlays of several, as PNG files.

    Parameters
    ----------
    run_dirs : Path or list of Path
        One run directory (or a one-element list): the paper's Fig. 2–7 for that run, plus
        ``safety.png`` for MuJoCo runs. Several: overlays (``coverage.png``,
        ``constraint.png``, ``stationary.png``).
    out_dir : Path, optional
        Where the PNGs go; default ``<run_dir>/figures`` for one run, required for several.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ValueError
        A run directory without ``timeseries.npz`` (the message names the path), an empty
        list, or several runs without ``out_dir``.
    """
    dirs = [Path(run_dirs)] if isinstance(run_dirs, str | Path) else [Path(d) for d in run_dirs]
    if not dirs:
        raise ValueError("make_figures needs at least one run directory, got none")
    runs = [load_run(d) for d in dirs]
    if len(runs) > 1:
        if out_dir is None:
            raise ValueError(
                f"out_dir is required when overlaying {len(runs)} runs "
                f"({', '.join(str(d) for d in dirs)})"
            )
        out = Path(out_dir)
        return [_coverage(runs, out), _constraint_panels(runs, out), _stationary(runs, out)]

    run = runs[0]
    out = Path(out_dir) if out_dir is not None else run.path / "figures"
    written = [
        _network(run, out),
        _time_series(
            run,
            "constraint",
            out,
            "communication constraint (cf. paper Fig. 3)",
            r"$c_i = r_i^{out} - r_i^{in}$",
            zero_line=True,
        ),
        _rates(run, out),
        _time_series(
            run,
            "multipliers",
            out,
            "Lagrange multipliers (cf. paper Fig. 5)",
            r"multiplier $\lambda_i$",
        ),
        _coverage(runs, out),
        _stationary(runs, out),
    ]
    if run.is_mujoco and "point_speed" in run.series:
        written.append(_safety(run, out))
    return written
