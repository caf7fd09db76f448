"""Every script in examples/ runs (found by glob: an example added later is run too), and the
walkthrough notebook executes from top to bottom with its figures inline."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def _env() -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg"}


def test_the_examples_are_there() -> None:
    names = {p.name for p in EXAMPLES}
    assert {"custom_sink.py", "sweep_table.py", "read_run.py", "gym_safety_filter.py"} <= names
    assert (ROOT / "examples" / "walkthrough.ipynb").is_file()


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script: Path, tmp_path: Path) -> None:
    """Each script as a user runs it, from a folder of their own (it writes under runs/)."""
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=_env(), capture_output=True, text=True,
        timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, f"{script.name}:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"


def test_walkthrough_notebook_runs_with_its_figures(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    for key, value in _env().items():
        monkeypatch.setenv(key, value)  # the kernel inherits this process's environment
    nb = nbformat.read(ROOT / "examples" / "walkthrough.ipynb", as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")  # kept clean
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 4  # three figures of the run and the notebook's own plot
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    for key in ("bodies_never_touch", "points_2rho_apart", "speed_within_alpha",
                "violation_bounded", "coverage_converged"):  # fmt: skip
        assert key in text
    assert (tmp_path / "runs" / "walkthrough" / "summary.json").is_file()
