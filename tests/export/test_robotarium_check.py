"""`covcomm check robotarium`: forbidden imports, unreachable initial conditions and the
Robotarium's errors in a simulated run each reject a submission, in the Robotarium's words."""

import textwrap
from pathlib import Path

import numpy as np
import pytest

from covcomm.cli import main
from covcomm.export.robotarium_check import check_submission, forbidden_imports, missing_here
from covcomm.export.robotarium_shim import drive_in_problems

#: Two robots driven head-on into each other, then the end call.
HEAD_ON = """
import numpy as np
import rps.robotarium as robotarium

ic = np.array([[-0.5, 0.5], [0.0, 0.0], [0.0, np.pi]])  # centres 1 m apart
r = robotarium.Robotarium(number_of_robots=2, show_figure=False, initial_conditions=ic,
                          sim_in_real_time=False)
for _ in range(100):
    r.get_poses()
    r.set_velocities(np.arange(2), np.array([[0.1, 0.1], [0.0, 0.0]]))
    r.step()
r.debug()
"""


def _folder(tmp_path: Path, main_py: str, **others: str) -> Path:
    (tmp_path / "main.py").write_text(textwrap.dedent(main_py))
    for name, text in others.items():
        (tmp_path / f"{name}.py").write_text(textwrap.dedent(text))
    return tmp_path


def test_collisions_are_counted_as_the_robotarium_counts_them(tmp_path: Path) -> None:
    # Centres 1 m apart, closing; the shifted centres (0.025 m ahead of each) are
    # |gap − 0.05| apart, a collision while −0.085 ≤ gap ≤ 0.185, validated before each step.
    # At 0.1 m/s each the gap after k steps is 1 − 0.0066 k: above 0.185 for all 100 steps.
    report = check_submission(_folder(tmp_path, HEAD_ON))
    assert report.admitted and report.imports == [] and report.drive_in == []
    assert report.rules["collision_errors"] == 0 and report.rules["steps"] == 100
    # At 0.2 m/s each, 1 − 0.0132 k: steps k = 62 … 82 (21 steps, one pair).
    faster = HEAD_ON.replace("[[0.1, 0.1], [0.0, 0.0]]", "[[0.2, 0.2], [0.0, 0.0]]")
    report = check_submission(_folder(tmp_path, faster))
    assert report.rules["collision_errors"] == 21 and report.rules["boundary_errors"] == 0
    assert "Errors detected, your script will NOT run on the Robotarium!" in report.text()
    assert "21 time steps where robots were too close" in report.text()
    assert report.text().endswith("NOT ADMITTED: your script will NOT run on the Robotarium.")


def test_forbidden_imports_are_named(tmp_path: Path) -> None:
    folder = _folder(
        tmp_path,
        "import helper\nimport numpy\nfrom scipy import sparse\n",
        helper="def f():\n    import piqp\n    from qpsolvers import solve_qp\n",
    )
    assert forbidden_imports(folder) == ["helper.py:2: piqp", "helper.py:3: qpsolvers"]


def test_forbidden_import_rejects_through_the_cli(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    folder = _folder(
        tmp_path, HEAD_ON.replace("import numpy as np", "import numpy as np\nimport mujoco  # noqa")
    )
    assert main(["check", "robotarium", str(folder)]) == 1
    out = capsys.readouterr().out
    assert "Imports not available on the Robotarium:" in out and "main.py:3: mujoco" in out
    assert "mujoco is not available on the Robotarium" not in out  # import ran before rps
    assert main(["check", "robotarium", str(tmp_path / "missing")]) == 2


def test_drive_in_problems() -> None:
    ok = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    assert drive_in_problems(ok) == []
    close = np.array([[0.0, 0.0, 0.0], [0.16, 0.0, np.pi]])  # points 0.06 m apart
    assert drive_in_problems(close) == [
        "initial conditions of robots 0 and 1 are 0.160 m apart, less than the 0.5 m the "
        "drive-in is known to reach",
        "initial conditions of robots 0 and 1 put their projected points 0.060 m apart, less "
        "than the drive-in barrier's 0.15 m",
    ]
    edge = np.array([[1.58, 0.0, 0.0]])
    assert "within a robot radius (0.055 m) of the boundary" in drive_in_problems(edge)[0]
    assert "more than the 22 charger slots" in drive_in_problems(np.zeros((23, 3)))[0]


def test_a_blocked_import_at_run_time_stops_the_script(tmp_path: Path) -> None:
    script = HEAD_ON.replace("r.debug()", "import piqp  # noqa\nr.debug()")
    report = check_submission(_folder(tmp_path, script))
    assert report.rules is None and report.returncode != 0 and not report.admitted
    assert "ImportError: piqp is not available on the Robotarium" in report.output
    assert "The script did not run to its end" in report.text()


def test_a_robotarium_library_missing_here_is_named_not_judged(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """A submission importing a library the Robotarium has but this Python lacks (gtsam here;
    cvxopt without the robotarium extra) is refused in one line with the fix, not NOT ADMITTED."""
    folder = _folder(
        tmp_path,
        HEAD_ON,
        helper="def f():\n    import gtsam\n    from typing import TYPE_CHECKING\n",
    )
    assert missing_here(folder) == ["gtsam"]
    assert main(["check", "robotarium", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"error: DIR {folder} imports gtsam, which the Robotarium has and this Python does not, "
        "so it cannot be run here: pip install 'covcomm[robotarium]'"
    ]
    (folder / "helper.py").write_text("import numpy\n")
    assert missing_here(folder) == []
