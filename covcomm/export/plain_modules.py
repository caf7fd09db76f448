"""A submission's modules: this project's own source copied as plain modules, their imports
rewritten (:func:`copy_modules`, :func:`rewrite_imports`).

A Robotarium script may import only Python's standard library and the Robotarium's list
(:data:`ROBOTARIUM_LIBRARIES`); the submission carries the modules of
:data:`ALGORITHM_MODULES` — the algorithm and the team controllers — copied from the installed
package at export time, so what is deployed is the code the testbed runs.
"""

from __future__ import annotations

import ast
from pathlib import Path

__all__ = ["ALGORITHM_MODULES", "ROBOTARIUM_LIBRARIES", "copy_modules", "rewrite_imports"]

#: The project's modules a submission carries, as (module, file name in the submission).
ALGORITHM_MODULES: dict[str, str] = {
    "covcomm.arena": "arena",
    "covcomm.numeric": "numeric",
    "covcomm.proximity": "proximity",
    "covcomm.geometry": "geometry",
    "covcomm.density": "density",
    "covcomm.coverage": "coverage",
    "covcomm.channel": "channel",
    "covcomm.routing": "routing",
    "covcomm.motion": "motion",
    "covcomm.network": "network",
    "covcomm.loop.margins": "margins",
    "covcomm.loop.controller": "controller",
    "covcomm.scenario.values": "scenario_values",
    "covcomm.teams": "teams",
    "covcomm.teams.robust": "robust",
}

#: What a Robotarium script may import besides Python's standard library and ``rps`` (the
#: import names of the Robotarium's library list, ``libraries.txt`` of its simulator V2).
ROBOTARIUM_LIBRARIES = frozenset(
    {
        "numpy", "scipy", "shapely", "cvxopt", "networkx", "sklearn", "torch", "torchvision",
        "torchaudio", "matplotlib", "cv2", "sympy", "mpmath", "gtsam", "gym", "pendulum",
        "PIL", "yaml", "joblib", "graphviz", "requests", "dateutil", "packaging", "rps",
    }
)  # fmt: skip


def _import_replacement(node: ast.stmt, copied: dict[str, str], indent: str) -> str | None:
    """The text replacing one import statement, or None to keep it."""
    if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
        mod = node.module
        if mod == "covcomm":
            parts = []
            for a in node.names:
                full = f"covcomm.{a.name}"
                if full not in copied:
                    return f"{indent}raise ImportError({full!r} + ' is not in this submission')"
                alias = a.asname or a.name
                tail = "" if alias == copied[full] else f" as {alias}"
                parts.append(f"{indent}import {copied[full]}{tail}")
            return "\n".join(parts)
        if mod.startswith("covcomm."):
            if mod not in copied:
                return f"{indent}raise ImportError({mod!r} + ' is not in this submission')"
            names = ", ".join(a.name + (f" as {a.asname}" if a.asname else "") for a in node.names)
            return f"{indent}from {copied[mod]} import {names}"
        if mod.split(".")[0] not in _allowed_top():
            return f"{indent}raise ImportError({mod!r} + ' is not available on the Robotarium')"
    elif isinstance(node, ast.Import):
        for a in node.names:
            top = a.name.split(".")[0]
            if top == "covcomm" or top not in _allowed_top():
                return (
                    f"{indent}raise ImportError({a.name!r} + ' is not available on the Robotarium')"
                )
    return None


def _allowed_top() -> frozenset[str]:
    import sys

    return ROBOTARIUM_LIBRARIES | frozenset(sys.stdlib_module_names)


def _type_checking_blocks(tree: ast.Module) -> list[ast.If]:
    return [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.If)
        and isinstance(n.test, ast.Name | ast.Attribute)
        and ast.unparse(n.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
    ]


def rewrite_imports(source: str, copied: dict[str, str]) -> str:
    """A module's source with its imports rewritten for a submission folder.

    Imports of the project's copied modules become imports of the plain modules; an import
    under ``if TYPE_CHECKING:`` of anything else becomes ``pass``; any other import of a module
    that is neither copied nor on the Robotarium's list (``piqp``, ``qpsolvers``, other project
    modules) becomes a ``raise ImportError`` where it stood, so only the path that needs it
    fails, and says why.
    """
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    typing_only = {id(s) for b in _type_checking_blocks(tree) for s in ast.walk(b) if s is not b}
    edits: list[tuple[int, int, str]] = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Import | ast.ImportFrom):
            continue
        indent = " " * node.col_offset
        new = _import_replacement(node, copied, indent)
        if new is not None and id(node) in typing_only:
            new = f"{indent}pass"
        if new is not None:
            edits.append((node.lineno - 1, node.end_lineno or node.lineno, new + "\n"))
    for start, end, text in sorted(edits, reverse=True):
        lines[start:end] = [text]
    out = "".join(lines)
    ast.parse(out)  # still Python
    return out


def copy_modules(out_dir: Path) -> list[str]:
    """Copy :data:`ALGORITHM_MODULES` into ``out_dir`` as plain modules; their file names."""
    import importlib

    written = []
    for module, name in ALGORITHM_MODULES.items():
        src = Path(importlib.import_module(module).__file__).read_text(encoding="utf-8")
        header = f"# Copied from {module} by `covcomm export robotarium` (imports rewritten).\n"
        (out_dir / f"{name}.py").write_text(
            header + rewrite_imports(src, ALGORITHM_MODULES), encoding="utf-8"
        )
        written.append(f"{name}.py")
    return written
