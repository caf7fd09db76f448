"""``covcomm render``: MP4 videos of run directories, read back with PyAV."""

import os
import re
import shutil
import subprocess
import sys
from dataclasses import replace

import av
import numpy as np
import pytest

from covcomm.cli import main
from covcomm.render import frame_rows, kinematic_headings, load_replay, parse_size, render_run
from covcomm.render.gl import Offscreen
from covcomm.render.scene import ReplayScene, _Adder, density_texture
from covcomm.run import run_scenario
from covcomm.scenario import DensityConfig, apply_overrides, load_scenario

DURATION_S = 1.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("render")
    scenario = load_scenario("paper-fast")
    out = {}
    for world in ("kinematic", "mujoco"):
        out[world] = root / world
        run_scenario(
            scenario, world=world, out_dir=out[world], duration_s=DURATION_S, figures=False
        )
    return out


def _read(path):
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
        return stream.codec_context.name, float(stream.average_rate), frames


@pytest.mark.parametrize("world", ["kinematic", "mujoco"])
def test_renders_an_h264_clip_of_every_recorded_frame(runs, world, tmp_path) -> None:
    replay = load_replay(runs[world])
    assert replay.world == world
    out = tmp_path / "clip.mp4"
    result = render_run(runs[world], out, fps=10, size=(96, 64))
    codec, fps, frames = _read(out)
    # 100 steps at 0.01 s span 0.99 s: frames at 0, 0.1, ..., 0.9 s.
    assert replay.steps == 100 and result.frames == 10 == len(frames)
    assert codec == "h264" and fps == 10.0
    assert all(f.shape == (64, 96, 3) for f in frames)
    assert np.ptp(frames[0].astype(int)) > 100  # a picture, not a blank frame


def test_default_output_is_video_mp4_in_the_run_directory(runs, tmp_path) -> None:
    run = tmp_path / "run"
    shutil.copytree(runs["kinematic"], run)
    assert main(["render", str(run), "--fps", "5", "--size", "48x32", "--quiet"]) == 0
    codec, fps, frames = _read(run / "video.mp4")
    assert (codec, fps, len(frames), frames[0].shape) == ("h264", 5.0, 5, (32, 48, 3))
    assert not list(run.glob(".*partial"))  # written aside, then moved into place


def test_interrupted_run_renders_the_rows_it_has(runs, tmp_path) -> None:
    run = tmp_path / "cut"
    shutil.copytree(runs["mujoco"], run)
    with np.load(run / "timeseries.npz") as z:
        arrays = {k: z[k] for k in z.files}
    # Cut after 0.4 s, one array a row longer than the others (as a run stopped mid-step).
    for k, v in arrays.items():
        if v.ndim >= 1 and v.shape[0] == 100:
            arrays[k] = v[: 41 if k == "t" else 40]
    np.savez(run / "timeseries.npz", **arrays)
    assert load_replay(run).steps == 40
    result = render_run(run, fps=10, size=(32, 32))
    assert result.frames == 4 == len(_read(run / "video.mp4")[2])  # 0, 0.1, 0.2, 0.3 s


def test_frames_sample_the_recorded_rows_in_real_time() -> None:
    t = 0.01 * np.arange(1, 301)  # recorded at t_k = 0.01 k, from 0.01 s
    rows = frame_rows(t, 30)
    assert rows.size == 90  # 2.99 s span
    np.testing.assert_array_less(t[rows] - 1e-12, t[0] + np.arange(90) / 30)
    assert np.all(t[np.minimum(rows + 1, 299)] > t[0] + np.arange(90) / 30 - 1e-12)


def test_kinematic_headings_follow_the_motion_and_hold_when_still() -> None:
    p = np.zeros((4, 2, 2))
    targets = p.copy()
    targets[1, 0] = [0.0, -1.0]  # robot 0 heads down at row 1, then stands still
    targets[2, 1] = [1.0, 1.0]  # robot 1 heads up-right at row 2
    h = kinematic_headings(p, targets, np.array([0.25, -0.5]))
    np.testing.assert_allclose(h[:, 0], [0.25, -np.pi / 2, -np.pi / 2, -np.pi / 2])
    np.testing.assert_allclose(h[:, 1], [-0.5, -0.5, np.pi / 4, np.pi / 4])


def test_mujoco_replay_puts_the_lookahead_on_the_recorded_point(runs) -> None:
    replay = load_replay(runs["mujoco"])
    d = replay.scenario.robot.lookahead_m
    ahead = replay.centres + d * np.stack([np.cos(replay.headings), np.sin(replay.headings)], -1)
    np.testing.assert_allclose(ahead, replay.positions, atol=1e-12)
    scene = ReplayScene(replay.scenario, width=32, height=32)
    scene.pose(replay.centres[50], replay.headings[50])
    sites = [scene.model.site(f"robot{i}/lookahead").id for i in range(replay.n_robots)]
    np.testing.assert_allclose(scene.data.site_xpos[sites, :2], replay.positions[50], atol=1e-12)


def test_density_texture_has_y_up() -> None:
    # One narrow bump at a texel centre in the upper right, (1.525, 1.45): texels are 0.05 m
    # wide (40 over 2 m) and 0.1 m high (20 over 2 m), row 0 at the top.
    scenario = replace(
        load_scenario("paper-slow"),
        density=DensityConfig(
            weights=[1.0], means=[[1.525, 1.45]], covariances=[[[0.05, 0.0], [0.0, 0.05]]]
        ),
    )
    rgb = density_texture(scenario, 40, 20).astype(int)
    row, col = np.unravel_index(np.argmin(rgb.sum(axis=2)), rgb.shape[:2])
    assert (row, col) == (5, 30)


def test_camera_frames_the_arena_with_y_up() -> None:
    scenario = load_scenario("paper-slow")
    scene = ReplayScene(scenario, width=160, height=120)
    np.testing.assert_allclose(scene.to_pixel(np.array([1.0, 1.0])), [80, 60])
    corners = scene.to_pixel(scenario.arena().vertices)
    assert np.all((corners > 0) & (corners < [160, 120]))  # the whole arena, with a margin
    scene.pose(scenario.initial_positions(), scenario.initial_headings())
    with Offscreen(scene.model, 160, 120, max_geom=scene.model.ngeom + 10) as screen:
        mj_scene = screen.update(scene.data, scene.camera, scene.option)
        _Adder(mj_scene).disc(np.array([0.3, 1.7]), 0.2, 0.06, (0.0, 0.0, 1.0, 1.0))
        image = screen.render().astype(int)
    blue = (image[..., 2] > 200) & (image[..., 0] < 60) & (image[..., 1] < 60)
    rows, cols = np.nonzero(blue)
    assert rows.size > 20
    expected = scene.to_pixel(np.array([0.3, 1.7]))  # upper left
    np.testing.assert_allclose([cols.mean() + 0.5, rows.mean() + 0.5], expected, atol=1.0)


def test_robots_are_drawn_at_the_scenarios_body_radius() -> None:
    scenario = apply_overrides(
        load_scenario("paper-slow"), ["robot.body_radius_m=0.05", "robot.allow_unsafe_margin=true"]
    )
    scene = ReplayScene(scenario, width=32, height=32)
    m = scene.model
    assert m.geom("robot3/shell").size[0] == pytest.approx(0.05)  # 0.035 in diffdrive.xml
    axle = np.linalg.norm(m.body("robot3/left_wheel").pos - m.body("robot3/right_wheel").pos)
    assert axle == pytest.approx(0.053 * 0.05 / 0.035)  # the whole robot, scaled


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--size", "640"], r"--size '640' must be WIDTHxHEIGHT"),
        (["--size", "641x480"], r"width 641 must be an even number"),
        (["--size", "8x8"], r"width 8 must be an even number of pixels in \[16, 4096\]"),
        (["--fps", "0"], r"--fps 0 must be in \[1, 240\]"),
        (["--fps", "2.5"], r"--fps '2.5' must be a whole number"),
        (["--out", "clip.avi"], r"must end in \.mp4"),
    ],
)
def test_bad_options_exit_2_with_one_line(runs, argv, message, capsys) -> None:
    assert main(["render", str(runs["kinematic"]), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert re.search(message, err), err


def test_bad_run_directory_exits_2(tmp_path, capsys) -> None:
    assert main(["render", str(tmp_path / "missing")]) == 2
    assert "is not a directory" in capsys.readouterr().err
    (tmp_path / "scenario.toml").write_text('name = "x"\n')
    assert main(["render", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no timeseries.npz" in err


def test_missing_gl_backend_is_one_line_exit_1(runs, tmp_path) -> None:
    # A fresh process (EGL's display is made once per process): ask for an EGL device that
    # does not exist.
    env = {**os.environ, "MUJOCO_GL": "egl", "MUJOCO_EGL_DEVICE_ID": "999"}
    argv = [sys.executable, "-m", "covcomm", "render", str(runs["kinematic"])]
    proc = subprocess.run(
        [*argv, "--out", str(tmp_path / "x.mp4"), "--size", "32x32"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 1
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert "MUJOCO_GL=egl failed" in proc.stderr and "apt-get install libegl1" in proc.stderr
    assert not (tmp_path / "x.mp4").exists()


def test_parse_size_accepts_spaces_and_capital_x() -> None:
    assert parse_size(" 320 X 240 ") == (320, 240)


# ---------------------------------------------------------------------- the frame's content
def _colour(image: np.ndarray, rgba: tuple[float, ...], tol: int = 40) -> np.ndarray:
    """(H, W) mask of the pixels within ``tol`` of ``rgba``'s colour in every channel."""
    want = np.round(255 * np.asarray(rgba[:3])).astype(int)
    return np.all(np.abs(image.astype(int) - want) <= tol, axis=-1)


def test_a_frame_shows_the_safe_cells_the_legend_and_the_metrics(runs) -> None:
    from covcomm.geometry import voronoi
    from covcomm.render import replay_metrics
    from covcomm.render.frame import FrameRenderer
    from covcomm.render.scene import SAFE_RGBA, STILL_RGBA, safe_polygons

    replay = load_replay(runs["kinematic"])
    row = replay.steps - 1
    metrics = replay_metrics(replay)
    assert metrics[row].t_s == replay.t[row]
    assert metrics[row].min_separation_ratio == pytest.approx(
        replay.separation.min() / (2 * replay.scenario.motion.safety_margin_m)
    )
    with FrameRenderer(replay.scenario, width=640, height=640, title="paper-fast") as frames:
        image = frames.draw(
            replay.positions[row], replay.centres[row], replay.headings[row],
            np.zeros(replay.n_robots, bool), metrics[row],
        ).copy()  # fmt: skip
        scene, (top, bottom) = frames.scene, frames.bands_px
    # The arena sits between the bands: its corners map inside rows [top, 640 - bottom).
    corners = scene.to_pixel(replay.scenario.arena().vertices)
    assert corners[:, 1].min() > top and corners[:, 1].max() < 640 - bottom
    # Safe cells: the midpoint of every edge of every F_i is drawn blue (within 1 pixel).
    blue = _colour(image, SAFE_RGBA)
    tess = voronoi(replay.positions[row], replay.scenario.arena())
    polygons = safe_polygons(tess, replay.scenario.arena(), 0.08)
    assert len(polygons) == replay.n_robots
    hits = total = 0
    for poly in polygons:
        mid = 0.5 * (poly + np.roll(poly, -1, axis=0))
        for c, r in scene.to_pixel(mid).astype(int):
            total += 1
            hits += bool(blue[r - 1 : r + 2, c - 1 : c + 2].any())
    assert hits >= 0.9 * total  # a link or a disc may lie over a few
    # The legend, below the arena: a magenta swatch (stationary), a blue one (safe cell); the
    # robots stood still, so magenta is also in the arena, but blue and magenta are in the band.
    band = slice(640 - bottom, 640)
    assert _colour(image[band], STILL_RGBA, tol=10).sum() > 30
    assert _colour(image[band], SAFE_RGBA, tol=10).sum() > 10
    # The metrics above: white text in the top band.
    white = np.all(image[:top] > 235, axis=-1)
    assert white.sum() > 200


def test_render_reports_progress_to_a_log(runs, tmp_path) -> None:
    """stderr not a terminal (a log, CI): a line at every tenth of the frames."""
    proc = subprocess.run(
        [sys.executable, "-m", "covcomm", "render", str(runs["kinematic"]), "--fps", "20",
         "--size", "32x32", "--out", str(tmp_path / "v.mp4")],
        capture_output=True, text=True, check=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )  # fmt: skip
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("render ")]
    assert lines == [f"render {2 * k}/20 frames ({10 * k} %)" for k in range(1, 11)]
