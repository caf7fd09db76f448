"""Small numeric helpers on stacks of planar vectors, shared by the algorithm and the testbed.

Examples
--------
>>> as_complex(np.array([[3.0, 4.0]]))
array([3.+4.j])
>>> row_norms(np.array([[3.0, 4.0], [0.0, 0.0]]))
array([5., 0.])
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_complex", "real_array", "row_norms"]


def as_complex(a: np.ndarray) -> np.ndarray:
    """(..., 2) float rows as (...) complex x + iy (a view when already contiguous float64)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.complex128)[..., 0]


def row_norms(d: np.ndarray) -> np.ndarray:
    """Euclidean norms of the rows of a (..., 2) float array ``d``, **which it overwrites**.

    The same numbers as ``np.linalg.norm(d, axis=-1)`` (``sqrt(d₀² + d₁²)``) with fewer calls;
    pass a temporary (``row_norms(a - b)``), never an array you keep.
    """
    d *= d
    return np.sqrt(d[..., 0] + d[..., 1])


def real_array(value: object, name: str) -> np.ndarray:
    """``value`` as a float64 array, refusing what is not real numbers: booleans, complex
    numbers (whose imaginary part a float conversion would drop), strings, objects.

    Raises
    ------
    TypeError
        Naming ``name`` and the dtype found.

    Examples
    --------
    >>> real_array([[1, 2]], "velocities")
    array([[1., 2.]])
    """
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be real numbers, got an array of dtype {a.dtype}")
    return a.astype(np.float64, copy=False)
