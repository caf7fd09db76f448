"""Bit-for-bit regression of the closed loop: SHA-256 of every array of ``timeseries.npz``.

Short runs of paper-slow and guarded-fast (kinematic 200 control steps, MuJoCo 50) must give
the digests recorded in ``tests/data/digests.json``: refactors of the loop, the worlds and the
outputs leave every number as it was. The digests hold for the versions pinned in
``constraints.txt`` (numpy's and MuJoCo's round-off is part of them) at numpy's X86_V3 (AVX2,
FMA3) kernels: on a processor with AVX-512, numpy dispatches some ufuncs (``exp`` among them) to
kernels whose last bits differ, which changed the rates, multipliers and c_i of paper-slow
within 200 steps while every position stayed the same. So the runs are made in a process with
the dispatch targets above X86_V3 disabled (``NPY_DISABLE_CPU_FEATURES``, read when numpy is
imported). After an intended change of numbers, regenerate them with
``python tests/covcomm/test_digests.py --write`` in a commit that says why.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from covcomm.run import run_scenario
from covcomm.scenario import apply_overrides, load_scenario

DIGESTS = Path(__file__).resolve().parents[1] / "data" / "digests.json"
#: (scenario, world, control steps)
CASES = (
    ("paper-slow", "kinematic", 200),
    ("guarded-fast", "kinematic", 200),
    ("paper-slow", "mujoco", 50),
    ("guarded-fast", "mujoco", 50),
)


def _array_digest(a: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def run_digests(name: str, world: str, steps: int, out: Path) -> dict[str, str]:
    """Digest of every array of the run's ``timeseries.npz``, by array name."""
    scenario = apply_overrides(
        load_scenario(name), ["trace.enabled=false", "run.stop_when_converged=false"]
    )
    dt = scenario.motion.control_period_s
    run_scenario(scenario, world=world, out_dir=out, duration_s=steps * dt, figures=False)
    with np.load(out / "timeseries.npz") as z:
        return {k: _array_digest(z[k]) for k in sorted(z.files)}


def _key(name: str, world: str, steps: int) -> str:
    return f"{name}/{world}/{steps}"


def _above_x86_v3() -> list[str]:
    """numpy's dispatch targets on this processor beyond X86_V3 (disabled for the digests)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    targets = list(__cpu_dispatch__)
    later = targets[targets.index("X86_V3") + 1 :] if "X86_V3" in targets else []
    return [t for t in later if __cpu_features__.get(t)]


def digests_at_x86_v3(name: str, world: str, steps: int, out: Path) -> dict[str, str]:
    """:func:`run_digests` in a process whose numpy runs its X86_V3 kernels."""
    env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=" ".join(_above_x86_v3()))
    args = [sys.executable, __file__, "--case", name, world, str(steps), str(out)]
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def test_only_x86_v3_kernels_in_the_digest_process() -> None:
    """The digest process really runs without the later kernels (else the digests would
    depend on the processor)."""
    env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=" ".join(_above_x86_v3()))
    code = (
        "from numpy._core._multiarray_umath import __cpu_features__ as f, __cpu_dispatch__ as d;"
        "i = list(d).index('X86_V3') if 'X86_V3' in d else len(d);"
        "print([t for t in list(d)[i + 1:] if f.get(t)])"
    )
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.stdout.strip() == "[]", done.stdout + done.stderr


@pytest.mark.parametrize(("name", "world", "steps"), CASES)
def test_timeseries_digests(tmp_path: Path, name: str, world: str, steps: int) -> None:
    expected = json.loads(DIGESTS.read_text())[_key(name, world, steps)]
    got = digests_at_x86_v3(name, world, steps, tmp_path / "run")
    assert sorted(got) == sorted(expected)
    changed = [k for k in expected if got[k] != expected[k]]
    assert not changed, f"arrays whose numbers changed: {changed}"


if __name__ == "__main__":
    if sys.argv[1:2] == ["--case"] and len(sys.argv) == 6:
        case_name, case_world, case_steps, case_out = sys.argv[2:]
        print(json.dumps(run_digests(case_name, case_world, int(case_steps), Path(case_out))))
        sys.exit(0)
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/covcomm/test_digests.py --write")
    table = {}
    with tempfile.TemporaryDirectory() as d:
        for i, case in enumerate(CASES):
            table[_key(*case)] = digests_at_x86_v3(*case, Path(d) / str(i))
    DIGESTS.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(f"wrote {DIGESTS}")
