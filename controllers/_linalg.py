"""numpy's and scipy's small-matrix linear algebra without their Python wrappers, for control steps.

Index: `solve`, `inv`.

`numpy.linalg.solve(a, b)` spends most of its ~5 us on a 3 x 3 to 6 x 6 system in
argument checks and an error-state context around one LAPACK call (the gufuncs of
numpy.linalg._umath_linalg). These call that gufunc directly: the same LAPACK
routine on the same arrays, so the same bits, at about a third of the cost. The one
difference: a singular matrix gives inf or nan (with numpy's floating-point warning),
not LinAlgError; in a run the controller's output is then not finite and the run
stops as diverged. float64 arguments only. With a numpy that does not have the
private module, the public functions are used.
"""

from __future__ import annotations

import numpy as np

try:
    from numpy.linalg import _umath_linalg
except ImportError:  # pragma: no cover - a numpy without the private module
    _umath_linalg = None


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with a x = b: numpy.linalg.solve for float64 a (n, n) and b (n,) or (n, k), bit for bit."""
    if _umath_linalg is None:
        return np.linalg.solve(a, b)
    if np.ndim(b) == 1:
        return _umath_linalg.solve1(a, b, signature="dd->d")
    return _umath_linalg.solve(a, b, signature="dd->d")


def inv(a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """a^-1: numpy.linalg.inv for a float64 (n, n), bit for bit; into `out` if given."""
    if _umath_linalg is None:
        return np.linalg.inv(a) if out is None else np.copyto(out, np.linalg.inv(a)) or out
    return _umath_linalg.inv(a, signature="d->d", out=out)
