"""report.make_figures on synthetic run directories (N=4 robots, K=1 AP, S=50 steps)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from covcomm.report import load_run, make_figures

N, K, S = 4, 1, 50
SINGLE = {
    "network.png",
    "constraint.png",
    "rates.png",
    "multipliers.png",
    "coverage.png",
    "stationary.png",
}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

SCENARIO = """\
name = "{name}"
seed = 0

[arena]
vertices = [[0, 0], [2, 0], [2, 2], [0, 2]]

[density]
scale = 0.25
normalized = false
weights = [0.5, 0.5]
means = [[2, 2], [0.1, 0.1]]
covariances = [[[2, 0], [0, 2]], [[2, 0], [0, 9]]]

[channel]
inner_m = 0.3
outer_m = 0.6

[access_points]
positions = [[1.0, 1.0]]
radius_m = 0.03

[motion]
speed_mps = {alpha}
control_period_s = 0.01
trust_region_m = 0.001
safety_margin_m = 0.08
"""


def make_run(root: Path, name: str, *, world: str = "kinematic", seed: int = 0) -> Path:
    """Write a plausible run directory: robots spread from a ring around the AP."""
    rng = np.random.default_rng(seed)
    run = root / name
    run.mkdir(parents=True)
    alpha = 0.1 if "slow" in name else 0.5
    t = np.arange(S) * 0.1
    ang = np.linspace(0, 2 * np.pi, N, endpoint=False) + 0.3
    tau = 2.0 if alpha < 0.2 else 0.8  # s; the fast run converges sooner
    radius = 0.2 + 0.35 * (1 - np.exp(-t / tau))  # (S,) m, final links within u
    pos = 1.0 + radius[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    rates = 0.1 + 0.03 * np.arange(N) + 0.01 * np.sin(t)[:, None]
    moving = rng.random((S, N)) < np.linspace(0.3, 0.9, N)
    arrays: dict[str, np.ndarray] = {
        "t": t,
        "positions": pos,
        "targets": pos + 0.001,
        "moving": moving,
        "coverage": 0.644 * (0.8 + 0.15 * (1 - np.exp(-t / tau))),
        "rates": rates,
        "constraint": 0.01 * rng.standard_normal((S, N)) * np.exp(-t / 3.0)[:, None],
        "multipliers": np.abs(np.cumsum(rng.standard_normal((S, N)), axis=0)) * 0.01,
        "access_points": np.array([[1.0, 1.0]]),
        # robots 0, 2 send to the AP, 1 and 3 relay through 0 and 2
        "routing_final": np.array(
            [
                [0, 0, 0, 0, 0.6],
                [0.5, 0, 0, 0, 0.2],
                [0, 0, 0, 0, 0.7],
                [0, 0, 0.4, 0, 0.1],
            ]
        ),
        "phi_mass": np.array(0.644),
    }
    if world == "mujoco":
        heading = np.broadcast_to(ang, (S, N)).copy()
        arrays |= {
            "headings": heading,
            "body_positions": pos - 0.01 * np.stack([np.cos(heading), np.sin(heading)], -1),
            "point_speed": alpha * (0.5 + 0.5 * rng.random((S, N))),
            "body_speed": alpha * (0.4 + 0.5 * rng.random((S, N))),
        }
    np.savez(run / "timeseries.npz", **arrays)
    (run / "scenario.toml").write_text(SCENARIO.format(name=name, alpha=alpha))
    summary = {
        "scenario": name,
        "world": world,
        "steps": S,
        "sim_time_s": float(t[-1]),
        "stationary_fraction": (1 - moving.mean(axis=0)).tolist(),
        "safety": {"two_rho_m": 0.16},
        "speed": {"alpha_mps": alpha},
    }
    (run / "summary.json").write_text(json.dumps(summary))
    return run


def assert_png(path: Path) -> None:
    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_MAGIC, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4), (path, img.shape)
    assert img.shape[0] > 200 and img.shape[1] > 300, (path, img.shape)
    rgb = img[..., :3]
    assert float(rgb.std()) > 0.01, f"{path} is (nearly) a single colour"
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 20, f"{path} has too few colours"


def test_single_kinematic_run(tmp_path: Path) -> None:
    run = make_run(tmp_path, "paper-slow")
    written = make_figures(run)
    assert {p.name for p in written} == SINGLE
    assert all(p.parent == run / "figures" for p in written)
    for p in written:
        assert_png(p)
    assert not (run / "figures" / "safety.png").exists()


def test_headless_without_pyplot(tmp_path: Path) -> None:
    """No display, no MPLBACKEND: figures still render, and pyplot is never imported."""
    run = make_run(tmp_path, "paper-slow")
    code = (
        "import sys; from covcomm.report import make_figures; "
        f"make_figures({str(run)!r}); "
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MPLBACKEND")}
    root = Path(__file__).resolve().parents[2]
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert_png(run / "figures" / "network.png")


def test_single_mujoco_run_adds_safety(tmp_path: Path) -> None:
    run = make_run(tmp_path, "guarded-fast", world="mujoco")
    out = tmp_path / "figs"
    written = make_figures([run], out)
    assert {p.name for p in written} == SINGLE | {"safety.png"}
    for p in written:
        assert p.parent == out
        assert_png(p)


def test_overlay_two_runs(tmp_path: Path) -> None:
    slow = make_run(tmp_path, "paper-slow", seed=1)
    fast = make_run(tmp_path, "paper-fast", seed=2)
    out = tmp_path / "compare"
    written = make_figures([slow, fast], out)
    assert {p.name for p in written} == {"coverage.png", "constraint.png", "stationary.png"}
    for p in written:
        assert p.parent == out
        assert_png(p)
    # side-by-side constraint panels: wider than the single-run figure
    single = make_figures(slow)
    wide = mpimg.imread(out / "constraint.png").shape[1]
    narrow = mpimg.imread(next(p for p in single if p.name == "constraint.png")).shape[1]
    assert wide > narrow


def test_overlay_requires_out_dir(tmp_path: Path) -> None:
    a, b = make_run(tmp_path, "paper-slow"), make_run(tmp_path, "paper-fast")
    with pytest.raises(ValueError, match="out_dir is required"):
        make_figures([a, b])


def test_missing_timeseries_names_path(tmp_path: Path) -> None:
    empty = tmp_path / "not-a-run"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"not-a-run.*timeseries\.npz"):
        make_figures(empty)
    with pytest.raises(ValueError, match="at least one run"):
        make_figures([])


def test_missing_array_is_named(tmp_path: Path) -> None:
    run = make_run(tmp_path, "paper-slow")
    with np.load(run / "timeseries.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if k != "multipliers"}
    np.savez(run / "timeseries.npz", **arrays)
    with pytest.raises(ValueError, match=r"lacks arrays \['multipliers'\]"):
        make_figures(run)


def test_load_run_metadata(tmp_path: Path) -> None:
    run = load_run(make_run(tmp_path, "paper-fast", world="mujoco"))
    assert run.name == "paper-fast" and run.is_mujoco and run.n_robots == N
    moving = run.series["moving"]
    np.testing.assert_allclose(run.stationary_fraction(), 1 - moving.mean(axis=0))
