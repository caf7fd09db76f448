"""Every command and code example the README and docs/ show runs, in a copy of the repository.

The ```bash blocks of README.md and docs/*.md are extracted and run, one bash session per file
(so `. .venv/bin/activate` carries over), each command checked for exit 0; every ```python block
runs as a script of its own. The test shortens
what would take long, and only that, by rewriting the commands (the text stays as a user reads
it):

- ``covcomm run …`` gets ``--duration 0.3`` (a given ``--duration`` is replaced);
- ``covcomm sweep FILE …`` runs a copy of FILE with two seeds of 0.3 s;
- ``python benchmarks/X.py …`` gets ``--quick --out <tmp>/X.json`` (every benchmark has a smoke
  mode and never overwrites ``benchmarks/results/`` here);
- ``python3 -m venv DIR`` makes a virtual environment that also sees this interpreter's
  packages (a .pth file), so the README's ``pip install`` installs covcomm itself and nothing
  from the network: CI runs the same install for real (``.ci/run``).

Not run: the README's test command (``python -m pytest``, this suite itself, which CI runs), and
nothing else — commands that open a window (the rerun viewer, MuJoCo's viewer) are shown in
the text as inline code, not in ``bash`` blocks.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import site
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
SHORT_S = 0.3


def bash_commands(path: Path) -> list[str]:
    """The commands of the ```bash blocks of a markdown file (continuations joined, comments
    and blank lines dropped)."""
    text = path.read_text(encoding="utf-8")
    out: list[str] = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, flags=re.M | re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s+#\s.*$", "", line).strip()  # a trailing comment
            if line and not line.startswith("#"):
                out.append(line)
    return out


def python_blocks(path: Path) -> list[str]:
    """The ```python blocks of a markdown file."""
    return re.findall(r"^```python\n(.*?)^```", path.read_text(encoding="utf-8"), flags=re.M | re.S)


def _short_sweep(arg: str, cwd: Path, tmp: Path) -> str:
    src = (cwd / arg) if not Path(arg).is_absolute() else Path(arg)
    data = tomllib.loads(src.read_text())
    lines = [f"{k} = {_toml(v)}" for k, v in data.items() if not isinstance(v, dict)]
    lines = [ln for ln in lines if not ln.startswith(("duration_s", "seeds"))]
    lines += [f"duration_s = {SHORT_S}", "seeds = 2"]
    scenario = data.get("scenario", "")
    if scenario.endswith(".toml"):  # relative to the sweep file: make it absolute
        lines = [ln for ln in lines if not ln.startswith("scenario")]
        lines.append(f"scenario = {_toml(str((src.parent / scenario).resolve()))}")
    for table in ("grid", "set", "family"):
        if table in data:
            lines.append(f"[{table}]")
            lines += [f'"{k}" = {_toml(v)}' for k, v in _flat(data[table]).items()]
    short = tmp / f"short-{src.name}"
    short.write_text("\n".join(lines) + "\n")
    return str(short)


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _flat(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = v
    return out


def _toml(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def shortened(command: str, cwd: Path, tmp: Path) -> str | None:
    """The command as the test runs it (None: not run here)."""
    parts = [p.strip() for p in command.split("&&")]
    out = []
    for part in parts:
        words = shlex.split(part)
        if words[:3] in (["python", "-m", "pytest"], ["python3", "-m", "pytest"]):
            return None  # the suite itself: CI runs it
        if words[:3] == ["python3", "-m", "venv"] or words[:3] == ["python", "-m", "venv"]:
            venv = words[3]
            pth = ";".join(site.getsitepackages())
            part = (
                f"{shlex.quote(sys.executable)} -m venv {shlex.quote(venv)} && "
                f"for d in {shlex.quote(venv)}/lib/python*/site-packages; do "
                f"printf '%s\\n' {' '.join(shlex.quote(p) for p in pth.split(';'))} "
                f'> "$d/_covcomm_test_parent.pth"; done'
            )
        elif words[:2] == ["covcomm", "run"]:
            if "--duration" in words:
                i = words.index("--duration")
                del words[i : i + 2]
            part = shlex.join([*words, "--duration", str(SHORT_S)])
        elif words[:2] == ["covcomm", "sweep"]:
            words[2] = _short_sweep(words[2], cwd, tmp)
            part = shlex.join(words)
        elif (
            len(words) > 1
            and words[0] in ("python", "python3")
            and words[1].startswith("benchmarks/")
        ):
            name = Path(words[1]).stem
            part = shlex.join([*words, "--quick", "--out", str(tmp / f"{name}.json")])
        out.append(part)
    return " && ".join(out)


def _copy_repo(dst: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split("\0")
    for f in filter(None, files):
        target = dst / f
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, target)


def test_every_doc_has_its_commands_extracted() -> None:
    readme = bash_commands(REPO / "README.md")
    assert any(c.startswith("python3 -m venv") for c in readme)  # the set-up
    assert any("covcomm run" in c for c in readme)
    assert any(c.startswith(("python -m pytest", "python3 -m pytest")) for c in readme)


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_commands_run(doc: Path, tmp_path: Path) -> None:
    commands = bash_commands(doc)
    if not commands:
        return  # a reference page without commands
    work = tmp_path / "repo"
    _copy_repo(work)
    script = ["set -euo pipefail"]
    for c in commands:
        run = shortened(c, work, tmp_path)
        if run is not None:
            script += [f"echo {shlex.quote('$ ' + c)} >&2", run]
    env = {k: v for k, v in os.environ.items() if not k.startswith("VIRTUAL_ENV")}
    env |= {"MPLBACKEND": "Agg", "PATH": os.path.dirname(sys.executable) + os.pathsep + env["PATH"]}
    if (REPO / ".git").exists():  # the copy has the files, not the history some commands read
        env["GIT_DIR"] = str(REPO / ".git")
    proc = subprocess.run(
        ["bash", "-c", "\n".join(script)],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, f"{doc.name}: a command failed\n{proc.stderr[-4000:]}"


@pytest.mark.parametrize(
    ("doc", "index"),
    [(d, i) for d in DOCS for i in range(len(python_blocks(d)))],
    ids=lambda v: v.name if isinstance(v, Path) else str(v),
)
def test_python_examples_run(doc: Path, index: int, tmp_path: Path) -> None:
    code = python_blocks(doc)[index]
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={**os.environ, "MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"{doc.name} example {index}:\n{proc.stderr[-3000:]}"
