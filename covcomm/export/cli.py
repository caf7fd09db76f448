"""``covcomm export robotarium`` and ``covcomm check robotarium``: their parsers and handlers.

::

    covcomm export robotarium SCENARIO_OR_RUN --out DIR [--controller paper|guarded|robust]
        [--set KEY=VALUE ...]
    covcomm check robotarium DIR

``SCENARIO_OR_RUN`` is a built-in name, a ``.toml`` path or a run directory (its
``scenario.toml``). ``--set`` overrides apply to the source scenario, except ``robot.*`` keys,
which choose the Robotarium's robot of the mapped one (``robot.preset=gternal``, the default, or
``gritsbot``). Exit codes as for every command: 0 written / admitted, 2 bad input or a
scenario that cannot be mapped (one line naming the value and its limit), 1 a submission that
would not be admitted.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_check", "add_export"]


def add_export(sub: Any) -> None:
    """Add ``covcomm export`` to the command line's subparsers."""
    exp = sub.add_parser(
        "export",
        help="write a deployable folder from a scenario",
        description="Write a deployable folder from a scenario: covcomm export robotarium "
        "SCENARIO_OR_RUN --out DIR [--controller paper|guarded|robust] (a Robotarium "
        "submission; --controller robust exports the robust controller with its speed "
        "governor's kappa calibrated on the Robotarium's model).",
    )
    targets = exp.add_subparsers(dest="target", required=True, metavar="TARGET")
    rob = targets.add_parser(
        "robotarium",
        help="a Robotarium submission (main.py and the algorithm's modules)",
        description="Map a scenario into the Robotarium's arena and write a submission folder.",
    )
    rob.add_argument(
        "source", metavar="SCENARIO_OR_RUN", help="built-in name, .toml path or run directory"
    )
    rob.add_argument("--out", type=Path, required=True, metavar="DIR", help="submission folder")
    rob.add_argument(
        "--controller",
        metavar="paper|guarded|robust",
        help="the team controller the submission runs, with its remedies: paper, guarded or "
        "robust (the speed governor's kappa calibrated on the Robotarium's model at export; "
        "default: the scenario's own)",
    )
    rob.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one key of the source (robot.* keys: of the mapped scenario)",
    )
    rob.add_argument("--force", action="store_true", help="replace an earlier submission in DIR")
    rob.set_defaults(func=_cmd_export_robotarium)


def add_check(sub: Any) -> None:
    """Add ``covcomm check`` to the command line's subparsers."""
    chk = sub.add_parser("check", help="check a deployable folder's admission rules")
    targets = chk.add_subparsers(dest="target", required=True, metavar="TARGET")
    rob = targets.add_parser(
        "robotarium",
        help="a Robotarium submission: imports, initial conditions, a simulated run",
        description="Check a submission against the Robotarium's admission rules.",
    )
    rob.add_argument("folder", type=Path, metavar="DIR", help="the submission folder")
    rob.set_defaults(func=_cmd_check_robotarium)


def _source(text: str) -> Any:
    from covcomm.scenario import load_scenario

    path = Path(text)
    if path.is_dir():
        path = path / "scenario.toml"
        if not path.is_file():
            from covcomm.cli import BadInput

            raise BadInput(f"SCENARIO_OR_RUN {text} is a directory without scenario.toml")
        return load_scenario(str(path))
    return load_scenario(text)


def _cmd_export_robotarium(args: argparse.Namespace) -> int:
    from covcomm.cli import BadInput
    from covcomm.export.robotarium import map_scenario, write_submission
    from covcomm.scenario import apply_overrides

    scenario = _source(args.source)
    robot = [o for o in args.overrides if o.strip().startswith("robot.")]
    rest = [o for o in args.overrides if o not in robot]
    if rest:
        scenario = apply_overrides(scenario, rest)
    out: Path = args.out
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not (args.force and (out / "main.py").is_file()):
            raise BadInput(
                f"--out {out} exists and is not empty (--force replaces an earlier submission)"
            )
    mapped, mapping = map_scenario(scenario, controller=args.controller, robot_overrides=robot)
    if out.exists() and args.force:
        for f in out.iterdir():
            if f.is_file():
                f.unlink()
    write_submission(mapped, mapping, out)
    n, r = mapped.robots.count, mapped.robot
    m = mapped.motion
    print(
        f"{mapping.source} -> Robotarium: q' = {mapping.scale:.4g} q + "
        f"({mapping.offset_m[0]:.4g}, {mapping.offset_m[1]:.4g}) m; {n} {r.preset} robots, "
        f"alpha {m.speed_mps:.4g} m/s, sigma {m.trust_region_m:.4g} m, "
        f"rho {m.safety_margin_m:.4g} m, "
        f"step 0.033 s, {mapped.run.duration_s:g} s"
    )
    for note in mapping.notes:
        print(f"  {note}")
    print(f"  controller {mapped.controller}")
    if mapped.controller == "robust":
        import json

        g = json.loads((out / "submission.json").read_text(encoding="utf-8"))["robust"]
        source = (
            "given"
            if g["overshoot"] is None
            else f"= 2M/(1-M), M = {g['overshoot']:.4g} the point-speed overshoot measured in "
            "the Robotarium's model"
        )
        print(
            f"  robust: speed governor kappa {g['kappa']:.4g} ({source}); plans at alpha_plan "
            f"{g['plan_speed_mps']:.4g} m/s = alpha / (1 + kappa)"
        )
    print(out)
    return 0


def _cmd_check_robotarium(args: argparse.Namespace) -> int:
    from covcomm.cli import BadInput
    from covcomm.export.robotarium_check import check_submission, missing_here

    if not (args.folder / "main.py").is_file():
        raise BadInput(f"DIR {args.folder} has no main.py")
    missing = missing_here(args.folder)
    if missing:
        raise BadInput(
            f"DIR {args.folder} imports {', '.join(missing)}, which the Robotarium has and this "
            "Python does not, so it cannot be run here: pip install 'covcomm[robotarium]'"
        )
    report = check_submission(args.folder)
    print(report.text())
    return 0 if report.admitted else 1
