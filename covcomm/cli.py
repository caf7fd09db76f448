"""The ``covcomm`` command line: parse, load, run, report. It alone owns exit codes.

Commands::

    covcomm run SCENARIO [--world kinematic|mujoco] [--duration S] [--out DIR] [--force]
                         [--set section.key=value ...] [--controller NAME|module:Class]
                         [--no-figures] [--quiet]
    covcomm list
    covcomm show SCENARIO [--set section.key=value ...]
    covcomm show --family NAME [--seed K] [--set section.key=value ...]
    covcomm report RUN_DIR [RUN_DIR ...] [--out DIR]
    covcomm render RUN_DIR [--out FILE.mp4] [--fps N] [--size WxH] [--quiet]
    covcomm sweep SWEEP.toml [--out DIR] [--workers N] [--scheduler tcp://HOST:PORT] [--quiet]
    covcomm report SWEEP_DIR [--out DIR]
    covcomm export robotarium SCENARIO_OR_RUN --out DIR [--controller NAME] [--set KEY=VALUE ...]
    covcomm check robotarium DIR
    covcomm --version

``covcomm sweep`` exits 1 when some runs failed (the others complete; ``sweep.csv`` has the
errors); see `covcomm.sweep`.

Exit codes: 0 success; 2 bad input (one line on stderr naming the field and value, nothing
created; for ``report``, a run directory whose data cannot be read, named by its path); 1 any
other failure (one line, ``COVCOMM_DEBUG=1`` shows the traceback; a run that failed after its
directory was claimed leaves a ``summary.json`` with ``"status": "failed"``, or, when even that
cannot be written, the line names it and what is on disk); 130 on Ctrl-C or SIGTERM, at any
moment (before the run directory exists nothing is written; after, the run stops at a step
boundary, writes its data and ``summary.json`` with ``"status": "interrupted"`` and leaves at
once, without figures: ``covcomm report RUN_DIR`` draws them; the table and the run directory
are printed as usual). An interrupt after the run released its directory exits with that
run's own status.

Override precedence: scenario file or built-in < ``--set`` (left to right) < ``--duration``,
``--controller``.

Importing this module is cheap (the scenario, the loop and the worlds are imported when a
command needs them), so Ctrl-C during start-up is an interrupt like any other.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import sys
import threading
import zipfile
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from covcomm.scenario import Scenario

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_FAILURE",
    "EXIT_OK",
    "build_parser",
    "exit_interrupted",
    "main",
]

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
DEFAULT_WORLD = "mujoco"
RUNS_ROOT = Path("runs")


class BadInput(Exception):
    """Bad command-line input other than a scenario field (paths, syntax)."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises BadInput instead of printing usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise BadInput(f"{self.prog}: {message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``covcomm``."""
    parser = _Parser(
        prog="covcomm",
        description="Communication-aware coverage control testbed (kinematic and MuJoCo).",
        epilog="Exit codes: 0 ok, 1 failure (COVCOMM_DEBUG=1 for the traceback), 2 bad input, "
        "130 interrupted (outputs still written).",
    )
    parser.add_argument("--version", action="version", version=f"covcomm {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_run(sub)
    _add_small(sub)
    _add_render(sub)
    _add_sweep(sub)
    from covcomm.export.cli import add_check, add_export

    add_export(sub)
    add_check(sub)
    return parser


def _add_run(sub: Any) -> None:
    from covcomm.sim.registry import world_kind, world_names

    run = sub.add_parser("run", help="run a scenario headless into a run directory")
    run.add_argument("scenario", metavar="SCENARIO", help="built-in name or .toml path")
    run.add_argument(
        "--world",
        choices=world_names(),
        default=None,
        help="simulator: "
        + "; ".join(f"{k.name}: {k.description}" for k in map(world_kind, world_names()))
        + f" (default the scenario's world key, else {DEFAULT_WORLD})",
    )
    run.add_argument(
        "--duration", type=float, metavar="S", help="simulated seconds (overrides run.duration_s)"
    )
    run.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="run directory, must not exist or be empty "
        "(default runs/<scenario>-<world>-<YYYYmmdd-HHMMSS>, never an existing one)",
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="replace --out if it holds an earlier run (never a directory that is not a run's)",
    )
    _add_set(run)
    run.add_argument(
        "--controller",
        metavar="NAME|module:Class",
        help="the team's controller: a registered name (paper, guarded, lloyd, "
        "lloyd-filtered, ...) or a class of your own as module:Class (overrides the "
        "scenario's controller key; default the scenario's, paper)",
    )
    run.add_argument(
        "--no-figures",
        dest="figures",
        action="store_false",
        help="leave figures/ out (their drawing costs 5-6 s at any team size); "
        "covcomm report RUN_DIR draws them later",
    )
    run.add_argument(
        "--live",
        nargs="?",
        const="spawn",
        metavar="URL",
        help="also stream the trace to a rerun viewer while the run runs (trace.rrd's "
        "entities and blueprint): spawn a local viewer, or connect to URL "
        "(rerun+http://HOST:PORT/proxy, e.g. of `rerun --serve-web` on a headless machine) "
        "or a port",
    )
    run.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bar and no result table; print only the run directory",
    )
    run.set_defaults(func=_cmd_run)


def _add_small(sub: Any) -> None:
    """``list``, ``show`` and ``report``."""
    lst = sub.add_parser("list", help="list the built-in scenarios")
    lst.set_defaults(func=_cmd_list)

    show = sub.add_parser(
        "show",
        help="print the fully resolved scenario as TOML (covcomm run FILE accepts it)",
    )
    show.add_argument("scenario", metavar="SCENARIO", nargs="?", help="built-in name or .toml path")
    show.add_argument(
        "--family",
        metavar="NAME",
        help="draw the scenario from a scenario family instead (paper, teams, irregular, "
        "sparse, robots)",
    )
    show.add_argument(
        "--seed", type=int, default=0, metavar="K", help="the family's draw (default 0)"
    )
    _add_set(show)
    show.set_defaults(func=_cmd_show)

    rep = sub.add_parser(
        "report",
        help="figures from finished run directories",
        description="One RUN_DIR: its figures (network, constraint, rates, multipliers, "
        "coverage, stationary, safety .png). Several: overlays, one colour per run: "
        "coverage.png (H, one line per run, ∫φ dashed), constraint.png (c_i, one panel per "
        "run, the violation bound drawn), stationary.png (grouped bars per robot) and "
        "safety.png (body gap against 0, point separation in units of 2ρ against 1, fastest "
        "point in units of α against 1). SWEEP_DIR: the sweep's figures and table.",
    )
    rep.add_argument("run_dirs", metavar="RUN_DIR", nargs="+", type=Path)
    rep.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="figure directory (default RUN_DIR/figures for one run, "
        "runs/report-<YYYYmmdd-HHMMSS> for several)",
    )
    rep.set_defaults(func=_cmd_report)


def _add_render(sub: Any) -> None:
    ren = sub.add_parser(
        "render",
        help="H.264 video of a run directory's trajectory (MuJoCo's renderer, headless EGL)",
        description="Replay the recorded trajectory of a run (MuJoCo or kinematic, complete "
        "or interrupted) in its MuJoCo scene, seen from above with y up: walls, AP masts, the "
        "density on the floor (YlOrBr, as in the figures), the Voronoi cells of the recorded "
        "points, their safe cells shrunk by rho (blue), the channel's links with R_ij > 0 "
        "(width ~ R_ij; the routing T_ij of each step is not recorded) and the controlled "
        "points (white: moving, magenta: stationary); above the arena t, H/∫φ, the smallest "
        "separation / 2ρ and the violation (now and so far), below it the legend. Real "
        "time: frame j shows the last recorded step at or before t0 + j/FPS. Progress on "
        "stderr (a line per tenth when it is not a terminal). Needs OpenGL: EGL by default "
        "(MUJOCO_GL=egl|osmesa|glfw).",
    )
    ren.add_argument("run_dir", metavar="RUN_DIR", type=Path)
    ren.add_argument(
        "--out",
        type=Path,
        metavar="FILE.mp4",
        help="video file (default RUN_DIR/video.mp4; replaced when the new one is complete)",
    )
    ren.add_argument("--fps", default="30", metavar="N", help="frames per second (default 30)")
    ren.add_argument(
        "--size", default="640x640", metavar="WxH", help="pixels, even sides (default 640x640)"
    )
    ren.add_argument("--quiet", action="store_true", help="no progress; print only the file")
    ren.set_defaults(func=_cmd_render)


def _add_sweep(sub: Any) -> None:
    from covcomm.sweep.spec import MAX_RUNS

    MAX_RUNS_TEXT = f"{MAX_RUNS:,}".replace(",", " ")  # noqa: N806
    swp = sub.add_parser(
        "sweep",
        help="run an ensemble or parameter grid of runs (resumable: run it again to resume)",
        description="Run every (grid point, seed) of SWEEP.toml as a run directory "
        "DIR/runs/<id>/ (scenario.toml, summary.json, timeseries.npz, trace.rrd if enabled; "
        "no per-run figures: covcomm report DIR/runs/<id> draws them), then write "
        "DIR/sweep.csv, DIR/summary.json, DIR/table.md and DIR/figures/. Running the same "
        "command again skips the finished runs and redoes the others. A sweep file plans at "
        f"most {MAX_RUNS_TEXT} runs (grid points × seeds, counted before any is built; split "
        "a larger study into several sweeps). Exit 0 all runs complete, 1 some failed, 2 bad "
        "input, 130 interrupted.",
    )
    swp.add_argument("sweep_file", metavar="SWEEP.toml", type=Path, help="the sweep file")
    swp.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="sweep directory, new or of this sweep (default runs/sweep-<file stem>)",
    )
    swp.add_argument(
        "--workers",
        type=_positive_int,
        metavar="N",
        help="local worker processes (default: the number of cores)",
    )
    swp.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run on this Dask cluster instead (pip install 'covcomm[dask]')",
    )
    swp.add_argument(
        "--quiet",
        action="store_true",
        help="no progress and no result table; print only the sweep directory",
    )
    swp.set_defaults(func=_cmd_sweep)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _add_set(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one key, value in TOML syntax (repeatable; later wins)",
    )


def _stamp() -> str:
    return datetime.now().strftime("%Y%m%d-%H%M%S")


def _version() -> str:
    import importlib.metadata as md

    try:
        return md.version("covcomm")
    except md.PackageNotFoundError:  # a source tree that was never installed
        from covcomm import __version__

        return __version__


def _resolve(
    scenario_arg: str,
    overrides: Sequence[str],
    duration: float | None,
    controller: str | None = None,
) -> Scenario:
    from covcomm.scenario import apply_overrides, load_scenario

    scenario = load_scenario(scenario_arg)
    extra = list(overrides)
    if duration is not None:
        extra.append(f"run.duration_s={duration!r}")
    if controller is not None:
        import json

        extra.append(f"controller={json.dumps(controller)}")
    return apply_overrides(scenario, extra) if extra else scenario


def _cmd_run(args: argparse.Namespace) -> int:
    from covcomm.sim.registry import world_names

    scenario = _resolve(args.scenario, args.overrides, args.duration, args.controller)
    from covcomm.teams import controller_class

    controller_class(scenario.controller)  # an unknown controller before anything is created
    world = args.world or scenario.world or DEFAULT_WORLD
    if world not in world_names():
        raise BadInput(
            f"world={world!r} (the scenario's world key) is not a registered world "
            f"({', '.join(world_names())})"
        )
    if args.out is not None:
        from covcomm.rundir import check_claimable

        check_claimable(args.out, force=args.force)
    progress = not args.quiet and sys.stderr.isatty()
    run = importlib.import_module("covcomm.run")
    try:
        result = run.run_scenario(
            scenario,
            world=world,
            out_dir=args.out,
            runs_root=RUNS_ROOT,
            force=args.force,
            progress=progress,
            figures=args.figures,
            sinks=_live_sinks(args.live, scenario),
        )
    except run.RunFailed as e:
        _say(f"error: {e}")
        return EXIT_FAILURE
    if not args.quiet:
        from covcomm.summary import summary_table

        print(summary_table(result.summary))
    print(result.out_dir)
    if result.summary.get("status") == "interrupted":
        _say(f"interrupted: incomplete run written to {result.out_dir}")
        return EXIT_INTERRUPTED
    return EXIT_OK


def _cmd_list(args: argparse.Namespace) -> int:
    from covcomm.scenario import BUILTINS

    width = max(len(name) for name in BUILTINS)
    for name, builtin in BUILTINS.items():
        print(f"{name:<{width}}  {builtin.description}")
    return EXIT_OK


def _cmd_show(args: argparse.Namespace) -> int:
    from covcomm.scenario import apply_overrides, dump_toml

    if (args.scenario is None) == (args.family is None):
        raise BadInput("covcomm show: give SCENARIO or --family NAME (see covcomm show --help)")
    if args.family is not None:
        from covcomm.scenario.families import draw_family

        if args.seed < 0:
            raise BadInput(f"--seed {args.seed} must be >= 0")
        scenario = draw_family(args.family, args.seed)
        if args.overrides:
            scenario = apply_overrides(scenario, args.overrides)
    else:
        scenario = _resolve(args.scenario, args.overrides, None)
    print(dump_toml(scenario), end="")
    return EXIT_OK


def _check_writable(path: Path, flag: str) -> None:
    """Refuse a path that is a file or whose nearest existing ancestor is not writable."""
    try:
        if path.exists() and not path.is_dir():
            raise BadInput(f"{flag} {path} exists and is not a directory")
        parent = path
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            raise BadInput(f"{flag} {path}: {parent} is not a directory")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise BadInput(f"{flag} {path}: {parent} is not writable")
    except OSError as e:
        raise BadInput(f"{flag} {path}: {e.strerror or e}") from None


def _live_sinks(target: str | None, scenario: Any) -> list[Any]:
    """``--live``: the sink that streams the trace to a viewer (none without the flag)."""
    if target is None:
        return []
    from covcomm.sinks import LiveTraceSink

    try:
        return [LiveTraceSink(target, stride=scenario.trace.stride)]
    except ValueError as e:
        raise BadInput(str(e)) from None


def _cmd_report(args: argparse.Namespace) -> int:
    run_dirs: list[Path] = args.run_dirs
    sweep = importlib.import_module("covcomm.sweep")
    if any(sweep.is_sweep_dir(d) for d in run_dirs):
        if len(run_dirs) > 1:
            raise BadInput("a sweep directory is reported alone: covcomm report SWEEP_DIR")
        if args.out is not None:
            _check_writable(args.out, "--out")
        sweep.report_sweep(run_dirs[0], args.out)
        print(args.out if args.out is not None else run_dirs[0] / "figures")
        return EXIT_OK
    for d in run_dirs:
        if not d.is_dir():
            raise BadInput(f"RUN_DIR {d} is not a directory")
    if args.out is not None:
        out_dir = args.out
    elif len(run_dirs) == 1:
        out_dir = run_dirs[0] / "figures"
    else:
        out_dir = RUNS_ROOT / f"report-{_stamp()}"
    _check_writable(out_dir, "--out")
    report = importlib.import_module("covcomm.report")
    try:
        drawn = report.make_figures(run_dirs, out_dir)
    except (ValueError, EOFError, zipfile.BadZipFile) as e:
        # The run data itself is bad (not a run directory, a truncated timeseries.npz,
        # unparsable scenario.toml or summary.json) or holds nothing to draw: bad input,
        # named by its path.
        raise BadInput(_bad_run_message(run_dirs, e)) from None
    for line in drawn.lines():  # what could not be drawn, and why
        _say(f"note: {line}")
    print(out_dir)
    return EXIT_OK


def _cmd_render(args: argparse.Namespace) -> int:
    render = importlib.import_module("covcomm.render")
    try:
        size, fps = render.parse_size(args.size), render.parse_fps(args.fps)
        replay = render.load_replay(args.run_dir)
    except ValueError as e:
        raise BadInput(str(e)) from None
    out = args.out if args.out is not None else args.run_dir / "video.mp4"
    if out.suffix.lower() != ".mp4":
        raise BadInput(f"--out {out} must end in .mp4 (the video is an H.264 MP4)")
    if out.is_dir():
        raise BadInput(f"--out {out} is a directory")
    _check_writable(out.parent, "--out")
    tty = sys.stderr.isatty()

    def progress(done: int, total: int) -> None:
        # a terminal: one line redrawn every 10 frames; a log: a line at every tenth
        if args.quiet:
            return
        if tty and (done == total or done % 10 == 0):
            end = "\n" if done == total else ""
            print(f"\rrender {done}/{total} frames", end=end, file=sys.stderr, flush=True)
        elif not tty and (10 * done) // total > (10 * (done - 1)) // total:
            print(f"render {done}/{total} frames ({100 * done // total} %)", file=sys.stderr)

    try:
        result = render.render_run(replay, out, fps=fps, size=size, progress=progress)
    except render.GLBackendError as e:
        _say(f"error: {e}")
        return EXIT_FAILURE
    if not args.quiet:
        _say(
            f"{result.frames} frames, {result.frames / result.fps:.1f} s of video at {result.fps} "
            f"fps covering {result.sim_span_s:.2f} s simulated, {result.width}x{result.height}, "
            f"OpenGL {result.backend}"
        )
    print(result.path)
    return EXIT_OK


def _cmd_sweep(args: argparse.Namespace) -> int:
    sweep = importlib.import_module("covcomm.sweep")
    out = args.out if args.out is not None else sweep.default_out_dir(args.sweep_file)
    _check_writable(out, "--out")
    result = sweep.run_sweep(
        args.sweep_file,
        out_dir=out,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.quiet,
    )
    if not args.quiet:
        print(result.table, end="")
    print(out)
    if result.orphans:
        _say(
            f"note: {len(result.orphans)} run directories in {out / 'runs'} are not in this "
            f"sweep (left as they are, not aggregated), e.g. {result.orphans[0]}"
        )
    runs = result.runs
    if result.interrupted:
        _say(f"interrupted: {runs['complete']} of {runs['total']} runs finished in {out}")
        return EXIT_INTERRUPTED
    if runs["failed"]:
        _say(f"{runs['failed']} of {runs['total']} runs failed; errors in {out / 'sweep.csv'}")
        return EXIT_FAILURE
    return EXIT_OK


def _bad_run_message(run_dirs: Sequence[Path], error: Exception) -> str:
    """One line naming the run directory at fault (all of them if the error does not say)."""
    text = " ".join(str(error).split())
    if any(str(d) in text for d in run_dirs):
        return text
    named = " ".join(str(d) for d in run_dirs)
    what = text if isinstance(error, ValueError) and text else f"{type(error).__name__}: {text}"
    return f"RUN_DIR {named}: unreadable run data: {what}"


def _say(message: str) -> None:
    print(" ".join(str(message).split()), file=sys.stderr)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is: handled like Ctrl-C."""


def _terminate(signum: int, frame: Any) -> None:  # noqa: ARG001
    raise _Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``covcomm`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    debug = os.environ.get("COVCOMM_DEBUG", "") not in ("", "0")
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _main(argv, debug)
    except KeyboardInterrupt:  # outside a run's own handling: before its claim, or after it
        return exit_interrupted()
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def exit_interrupted() -> int:
    """The exit of an interrupt that reached ``main``: the truth about what is on disk."""
    from covcomm.rundir import claimed

    dirs = claimed()
    if not dirs:
        _say("interrupted (nothing written)")
        return EXIT_INTERRUPTED
    out = dirs[-1]  # a run's own handling wrote its summary before the lock was released
    try:
        status = json.loads((out / "summary.json").read_text())["status"]
    except (OSError, ValueError, KeyError, TypeError):
        _say(f"interrupted: {out} has no readable summary.json")
        return EXIT_INTERRUPTED
    codes = {"complete": EXIT_OK, "failed": EXIT_FAILURE}
    _say(f"interrupted after the run: {status} run written to {out}")
    return codes.get(status, EXIT_INTERRUPTED)


def _main(argv: Sequence[str] | None, debug: bool) -> int:
    from covcomm.rundir import RunDirError
    from covcomm.scenario import ScenarioError

    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # --help, --version
            return int(e.code or 0) if not isinstance(e.code, str) else EXIT_BAD_INPUT
        return int(args.func(args))
    except (ScenarioError, BadInput, RunDirError) as e:
        _say(f"error: {e}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        raise
    except Exception as e:
        if debug:
            raise
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        _say(
            f"error: {type(e).__name__}{': ' + first if first else ''} "
            "(rerun with COVCOMM_DEBUG=1 for the traceback)"
        )
        return EXIT_FAILURE
