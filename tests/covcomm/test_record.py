"""Incremental recorder: round trip across flush buffers, dtypes, constants, empty runs,
shape and name errors, and bounded memory over a long run."""

import subprocess
import sys

import numpy as np
import pytest

from covcomm.record import Recorder


def rows(n, seed=0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        yield {
            "t": 0.01 * k,
            "x": rng.normal(size=(5, 2)),
            "moving": rng.random(5) < 0.5,
            "status": rng.integers(-3, 5, 5).astype(np.int8),
            "count": np.int64(k * 1_000_000_007),
            "feasible": bool(k % 3 == 0),
        }


@pytest.mark.parametrize("buffer_steps,n", [(7, 50), (1, 5), (50, 50), (512, 3)])
def test_round_trip_across_flush_buffers(tmp_path, buffer_steps, n):
    path = tmp_path / "ts.npz"
    rec = Recorder(path, buffer_steps=buffer_steps)
    data = list(rows(n))
    for r in data:
        rec.append(**r)
    assert rec.steps == n
    constants = {"n_robots": np.array(5), "aps": np.array([[0.6, 1.0], [1.4, 1.0]])}
    rec.finalize(constants=constants)
    with np.load(path) as z:
        assert set(z.files) == set(data[0]) | set(constants)
        for name in data[0]:
            expect = np.stack([np.asarray(r[name]) for r in data])
            got = z[name]
            assert got.dtype == expect.dtype, name
            assert got.shape == (n, *np.shape(data[0][name])), name
            np.testing.assert_array_equal(got, expect, err_msg=name)
        assert z["moving"].dtype == np.bool_ and z["status"].dtype == np.int8
        assert z["x"].dtype == np.float64 and z["t"].dtype == np.float64
        assert int(z["n_robots"]) == 5
        np.testing.assert_array_equal(z["aps"], constants["aps"])
    # The raw files are gone; only the npz remains.
    assert [p.name for p in tmp_path.iterdir()] == ["ts.npz"]


def test_non_default_dtypes_are_kept(tmp_path):
    rec = Recorder(tmp_path / "ts.npz", buffer_steps=2)
    for k in range(5):
        rec.append(a=np.float32(k + 0.5), b=np.arange(k, k + 3, dtype=np.uint16))
    rec.finalize()
    with np.load(tmp_path / "ts.npz") as z:
        assert z["a"].dtype == np.float32 and z["b"].dtype == np.uint16
        np.testing.assert_array_equal(z["a"], np.arange(5, dtype=np.float32) + 0.5)
        np.testing.assert_array_equal(z["b"], np.arange(3)[None] + np.arange(5)[:, None])


def test_finalize_after_zero_rows(tmp_path):
    path = tmp_path / "ts.npz"
    rec = Recorder(path, buffer_steps=7)
    assert rec.steps == 0
    rec.finalize(constants={"seed": np.array(3)})
    with np.load(path) as z:
        assert z.files == ["seed"] and int(z["seed"]) == 3
    empty = Recorder(tmp_path / "empty.npz")
    empty.finalize()
    with np.load(tmp_path / "empty.npz") as z:
        assert z.files == []


def test_wrong_shape_raises_naming_the_array(tmp_path):
    rec = Recorder(tmp_path / "ts.npz", buffer_steps=3)
    rec.append(t=0.0, x=np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"x must have shape \(4, 2\), got \(3, 2\)"):
        rec.append(t=1.0, x=np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"t must have shape \(\), got \(1,\)"):
        rec.append(t=[1.0], x=np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"row names \['t'\] differ from the first row's"):
        rec.append(t=1.0)
    with pytest.raises(ValueError, match=r"row names \['t', 'x', 'y'\] differ"):
        rec.append(t=1.0, x=np.zeros((4, 2)), y=1)


_MEMORY_RUN = """
import sys, tracemalloc
import numpy as np
from covcomm.record import Recorder

n = 200_000
x = np.arange(3, dtype=float)
flag = np.array([True, False])
tracemalloc.start()
rec = Recorder(sys.argv[1], buffer_steps=512)
for k in range(n):
    rec.append(t=float(k), x=x, flag=flag)
_, peak_append = tracemalloc.get_traced_memory()
rec.finalize()
_, peak = tracemalloc.get_traced_memory()
print(peak_append, peak)
"""


def test_memory_stays_bounded_over_200k_rows(tmp_path):
    """Measured in a process of its own: tracemalloc counts every thread's allocations, and
    threads other tests leave behind (a trace's or a cluster's) allocate meanwhile."""
    n = 200_000
    path = tmp_path / "ts.npz"
    done = subprocess.run(
        [sys.executable, "-c", _MEMORY_RUN, str(path)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    peak_append, peak = map(int, done.stdout.split())
    # The series alone is 200 000 × (8 + 24 + 2) B = 6.8 MB; in RAM only 512 rows are.
    assert peak_append < 2 * 2**20, peak_append
    assert peak < 10 * 2**20, peak
    x = np.arange(3, dtype=float)
    with np.load(path) as z:
        assert z["t"].shape == (n,) and z["x"].shape == (n, 3) and z["flag"].shape == (n, 2)
        assert z["t"][-1] == n - 1 and z["flag"].dtype == np.bool_
        np.testing.assert_array_equal(z["x"][12345], x)


def test_rejected_row_leaves_no_partial_row(tmp_path):
    rec = Recorder(tmp_path / "ts.npz", buffer_steps=3)
    rec.append(t=0.0, x=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="x must have shape"):
        rec.append(t=1.0, x=np.zeros((3, 2)))
    rec.append(t=2.0, x=np.ones((4, 2)))
    rec.finalize()
    with np.load(tmp_path / "ts.npz") as z:
        np.testing.assert_array_equal(z["t"], [0.0, 2.0])


def test_new_recorder_ignores_stale_partial_files(tmp_path):
    path = tmp_path / "ts.npz"
    old = Recorder(path, buffer_steps=5)
    for k in range(10):
        old.append(t=float(k))  # flushed twice, never finalised (interrupted run)
    new = Recorder(path, buffer_steps=5)
    for k in range(3):
        new.append(t=100.0 + k)
    new.finalize()
    with np.load(path) as z:
        np.testing.assert_array_equal(z["t"], [100.0, 101.0, 102.0])


def test_rows_are_copied_when_appended(tmp_path):
    rec = Recorder(tmp_path / "ts.npz", buffer_steps=4)
    x = np.zeros(3)
    for k in range(6):
        x[:] = k
        rec.append(x=x)  # the same array, changed in place after each call
    rec.finalize()
    with np.load(tmp_path / "ts.npz") as z:
        np.testing.assert_array_equal(z["x"], np.repeat(np.arange(6.0)[:, None], 3, axis=1))
