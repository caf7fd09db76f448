"""``covcomm check robotarium DIR``: a submission checked against the Robotarium's admission rules.

Three checks, each in the Robotarium's own terms:

1. *Imports*, statically: every ``import`` of every ``.py`` file in DIR (at any depth of the
   code, ``if TYPE_CHECKING:`` blocks excepted) names Python's standard library, a library of
   the Robotarium's list (:data:`~covcomm.export.robotarium.ROBOTARIUM_LIBRARIES`), ``rps`` or
   a module of DIR itself.
2. *Initial conditions* the drive-in reaches
   (:func:`~covcomm.export.robotarium_shim.drive_in_problems`).
3. *A simulated run*: ``python main.py`` in DIR with the Robotarium's V2 interface provided by
   :mod:`covcomm.export.robotarium_shim` over its published model, which counts boundary
   errors, collision errors and actuator-limit warnings as the Robotarium does and prints its
   verdict in its words.

The submission is admitted when all three pass: no import off the list, reachable initial
conditions, the script ran to its end (``debug()`` called) with no boundary and no collision
error. Wheel-limit warnings are reported, and do not reject.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from covcomm.export.robotarium import ROBOTARIUM_LIBRARIES

__all__ = ["CheckReport", "check_submission", "forbidden_imports", "missing_here"]

_SHIM_INIT = '"""covcomm check: the Robotarium\'s interface over its published model."""\n'
_SHIM_ROBOTARIUM = "from covcomm.export.robotarium_shim import Robotarium  # noqa: F401\n"


def _typing_only(tree: ast.Module) -> set[int]:
    ids: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
            "TYPE_CHECKING",
            "typing.TYPE_CHECKING",
        ):
            ids |= {id(n) for n in ast.walk(node) if n is not node}
    return ids


def forbidden_imports(folder: Path) -> list[str]:
    """Imports in ``folder``'s Python files that the Robotarium does not have, as
    ``"file:line: module"``."""
    local = {p.stem for p in folder.glob("*.py")} | {
        p.name for p in folder.iterdir() if p.is_dir() and (p / "__init__.py").is_file()
    }
    allowed = ROBOTARIUM_LIBRARIES | frozenset(sys.stdlib_module_names) | local
    out = []
    for path in sorted(folder.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        skip = _typing_only(tree)
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                if name.split(".")[0] not in allowed:
                    out.append(f"{path.relative_to(folder)}:{node.lineno}: {name}")
    return out


def missing_here(folder: Path) -> list[str]:
    """The Robotarium's libraries ``folder``'s Python files import that this interpreter does
    not have (e.g. cvxopt without the ``robotarium`` extra): the simulated run would fail on
    them here although the Robotarium has them."""
    local = {p.stem for p in folder.glob("*.py")}
    wanted: set[str] = set()
    for path in sorted(folder.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        skip = _typing_only(tree)
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                wanted |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                wanted.add(node.module.split(".")[0])
    third_party = (wanted & ROBOTARIUM_LIBRARIES) - local - {"rps"}
    return sorted(m for m in third_party if importlib.util.find_spec(m) is None)


@dataclasses.dataclass(frozen=True, kw_only=True)
class CheckReport:
    """What ``covcomm check robotarium`` found.

    Attributes
    ----------
    folder : Path
    imports : list of str
        Forbidden imports (``file:line: module``).
    drive_in : list of str
        Why the drive-in would not reach the initial conditions.
    rules : dict or None
        The run's counters (:meth:`~covcomm.sim.robotarium_model.RuleCounts.as_dict`); None
        when the script did not reach ``debug()``.
    output : str
        What the script printed (its last lines when it failed).
    returncode : int
        The script's exit code.
    """

    folder: Path
    imports: list[str]
    drive_in: list[str]
    rules: dict[str, Any] | None
    output: str
    returncode: int

    @property
    def admitted(self) -> bool:
        """All three checks passed."""
        return (
            not self.imports
            and not self.drive_in
            and self.rules is not None
            and self.returncode == 0
            and bool(self.rules["admitted"])
        )

    def text(self) -> str:
        """The report, the Robotarium's verdict first."""
        lines = [f"covcomm check robotarium {self.folder}"]
        if self.imports:
            lines.append("Imports not available on the Robotarium:")
            lines += [f"\t {i}" for i in self.imports]
        else:
            lines.append("Imports: only Python's standard library, the Robotarium's list and DIR.")
        if self.rules is None:
            tail = "\n".join(self.output.strip().splitlines()[-5:])
            lines.append(f"The script did not run to its end (exit {self.returncode}):\n{tail}")
        else:
            r = self.rules
            lines.append(self.output.strip())
            lines.append(
                f"Counted over {r['steps']} steps of 0.033 s: {r['boundary_errors']} boundary "
                f"errors, {r['collision_errors']} collision errors (closest shifted centres "
                f"{_m(r['min_collision_distance_m'])}, the rule 0.135 m), "
                f"{r['actuator_warnings']} actuator-limit warnings; closest centre to the "
                f"boundary {_m(r['min_boundary_distance_m'])}."
            )
        if self.drive_in:
            lines.append("The drive-in would not reach the initial conditions:")
            lines += [f"\t {p}" for p in self.drive_in]
        lines.append(
            "ADMITTED: the Robotarium's rules hold for this submission."
            if self.admitted
            else "NOT ADMITTED: your script will NOT run on the Robotarium."
        )
        return "\n".join(lines)


def _m(value: float | None) -> str:
    return "none" if value is None else f"{value:.4f} m"


def check_submission(folder: Path, *, timeout_s: float = 3600.0) -> CheckReport:
    """Run the three checks on the submission in ``folder`` (module docstring)."""
    folder = Path(folder)
    imports = forbidden_imports(folder)
    with tempfile.TemporaryDirectory(prefix="covcomm-robotarium-") as tmp:
        shim = Path(tmp) / "rps"
        shim.mkdir()
        (shim / "__init__.py").write_text(_SHIM_INIT)
        (shim / "robotarium.py").write_text(_SHIM_ROBOTARIUM)
        report = Path(tmp) / "report.json"
        env = dict(os.environ)
        here = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (tmp, here, env.get("PYTHONPATH", "")) if p)
        env.update(
            MPLBACKEND="Agg",
            ROBOTARIUM_SHOW_FIGURE="0",
            COVCOMM_ROBOTARIUM_REPORT=str(report),
        )
        proc = subprocess.run(
            [sys.executable, "main.py"],
            cwd=folder,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
        rules = json.loads(report.read_text()) if report.is_file() else None
    drive_in = [] if rules is None else list(rules.pop("drive_in_problems"))
    output = proc.stdout if rules is not None else proc.stdout + proc.stderr
    return CheckReport(
        folder=folder,
        imports=imports,
        drive_in=drive_in,
        rules=rules,
        output=output,
        returncode=proc.returncode,
    )
