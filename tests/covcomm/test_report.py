"""report.make_figures on synthetic run directories (N=4 robots, K=1 AP, S=50 rows)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from report_runs import synthetic_run

from covcomm.report import FigureReport, draw_figures, load_run, make_figures
from covcomm.report.safety import DISC_GAP_LABEL, GAP_LABEL

SINGLE = {
    "network.png",
    "constraint.png",
    "rates.png",
    "multipliers.png",
    "coverage.png",
    "stationary.png",
    "safety.png",
}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_png(path: Path) -> None:
    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_MAGIC, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4), (path, img.shape)
    assert img.shape[0] > 200 and img.shape[1] > 300, (path, img.shape)
    rgb = img[..., :3]
    assert float(rgb.std()) > 0.01, f"{path} is (nearly) a single colour"
    q = np.round(rgb * 255).astype(np.uint32)
    colours = np.unique((q[..., 0] << 16) | (q[..., 1] << 8) | q[..., 2])
    assert colours.size > 20, f"{path} has too few colours"


def test_single_run(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "paper-slow")
    report = make_figures(run)
    assert isinstance(report, FigureReport)
    assert report.names == SINGLE and report.omitted == () and report.lines() == []
    assert all(p.parent == run / "figures" for p in report.written)
    for p in report.written:
        assert_png(p)


def test_headless_without_pyplot(tmp_path: Path) -> None:
    """No display, no MPLBACKEND: figures still render, and pyplot is never imported."""
    run = synthetic_run(tmp_path, "paper-slow")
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


def test_out_dir(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "guarded-fast", body_speed=True)
    out = tmp_path / "figs"
    report = make_figures([run], out)
    assert report.names == SINGLE
    for p in report.written:
        assert p.parent == out
        assert_png(p)


def _drawn(run: Path) -> tuple[set[str], set[str]]:
    """The figures ``run`` gets, and the labels of the lines of its safety figure."""
    figures, omitted = draw_figures([load_run(run)])
    assert omitted == []
    labels = {line.get_label() for ax in figures["safety.png"].axes for line in ax.get_lines()}
    return set(figures), labels


def test_what_is_drawn_follows_the_arrays_not_the_world_name(tmp_path: Path) -> None:
    # Same arrays, different world names: the same figures and panels.
    a = _drawn(synthetic_run(tmp_path, "a", world="mujoco"))
    b = _drawn(synthetic_run(tmp_path, "b", world="kinematic"))
    assert a[0] == b[0] == SINGLE
    # only the words differ: the kinematic world's bodies are discs, not chassis
    assert GAP_LABEL in a[1] and DISC_GAP_LABEL in b[1]
    assert a[1] - {GAP_LABEL} == b[1] - {DISC_GAP_LABEL}
    assert "max chassis speed at t" not in a[1]
    # The chassis speed is drawn when body_speed is present, whatever the world says.
    c = _drawn(synthetic_run(tmp_path, "c", world="kinematic", body_speed=True))
    assert "max chassis speed at t" in c[1]


def test_overlay_two_runs(tmp_path: Path) -> None:
    slow = synthetic_run(tmp_path, "paper-slow", seed=1)
    fast = synthetic_run(tmp_path, "paper-fast", seed=2, world="mujoco", body_speed=True)
    out = tmp_path / "compare"
    report = make_figures([slow, fast], out)
    assert report.names == {"coverage.png", "constraint.png", "stationary.png", "safety.png"}
    assert report.omitted == ()
    for p in report.written:
        assert p.parent == out
        assert_png(p)
    # side-by-side constraint panels: wider than the single-run figure
    single, _ = draw_figures([load_run(slow)])
    wide = mpimg.imread(out / "constraint.png").shape[1]
    assert wide > single["constraint.png"].get_size_inches()[0] * single["constraint.png"].dpi
    figures, _ = draw_figures([load_run(slow), load_run(fast)])
    coverage_lines = [ln.get_label() for ln in figures["coverage.png"].axes[0].get_lines()]
    assert any(label.startswith("paper-slow (kinematic)") for label in coverage_lines)
    assert any(label.startswith("paper-fast (mujoco)") for label in coverage_lines)
    assert len(figures["constraint.png"].axes) == 2


def test_overlay_requires_out_dir(tmp_path: Path) -> None:
    a, b = synthetic_run(tmp_path, "paper-slow"), synthetic_run(tmp_path, "paper-fast")
    with pytest.raises(ValueError, match="out_dir is required"):
        make_figures([a, b])
    with pytest.raises(ValueError, match="at least one run"):
        make_figures([])


def test_load_run_metadata(tmp_path: Path) -> None:
    path = synthetic_run(tmp_path, "paper-fast", world="mujoco", n=5, margin=0.002)
    run = load_run(path)
    assert (run.name, run.world, run.n_robots, run.rows) == ("paper-fast", "mujoco", 5, 50)
    assert run.label == "paper-fast (mujoco)" and run.status == "complete"
    assert (run.alpha_mps, run.two_rho_m, run.routing_margin) == (0.5, 0.16, 0.002)
    assert run.dt_s == 0.1 and run.phi_mass == pytest.approx(0.644)
    moving = run.series["moving"]
    np.testing.assert_allclose(run.stationary_fraction(), 1 - moving.mean(axis=0))
    # the older flag still gives a status
    summary = json.loads((path / "summary.json").read_text())
    del summary["status"]
    summary["incomplete"] = True
    (path / "summary.json").write_text(json.dumps(summary))
    assert load_run(path).status == "interrupted"


def test_summary_in_hand_stands_in_for_summary_json(tmp_path: Path) -> None:
    """A run draws its figures before it writes summary.json: it passes the summary."""
    run = synthetic_run(tmp_path, "paper-fast", summary={"world": None, "status": None})
    (run / "summary.json").unlink()
    summary = {"world": "mujoco", "status": "interrupted", "sim_time_s": 4.0}
    summary["safety"] = {"contacts": {"robot_robot": 7, "robot_wall": 0, "robot_ap": 1}}
    loaded = load_run(run, summary=summary)
    assert loaded.label == "paper-fast (mujoco)" and loaded.status == "interrupted"
    figures, _ = draw_figures([loaded])
    assert figures["coverage.png"].axes[0].get_title() == (
        "paper-fast (mujoco): coverage objective (cf. paper Fig. 6)\n[run interrupted at t = 4 s]"
    )
    assert "robot–robot 7, robot–wall 0, robot–AP 1" in figures["safety.png"].axes[0].get_title()
    out = tmp_path / "figs"
    assert make_figures(run, out, summary=summary).names == SINGLE
    with pytest.raises(ValueError, match="summary= is for one run directory"):
        make_figures([run, run], out, summary=summary)
