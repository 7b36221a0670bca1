"""numpy's and scipy's small-matrix linear algebra without their Python wrappers, for control steps.

Index: `solve`, `inv`, `eigvalsh`, `eigh_generalized`, `expm`.

`numpy.linalg.solve(a, b)` spends most of its ~5 us on a 3 x 3 to 6 x 6 system in
argument checks and an error-state context around one LAPACK call (the gufuncs of
numpy.linalg._umath_linalg). These call that gufunc directly: the same LAPACK
routine on the same arrays, so the same bits, at about a third of the cost. The one
difference: a singular matrix gives inf or nan (with numpy's floating-point warning),
not LinAlgError; in a run the controller's output is then not finite and the run
stops as diverged. float64 arguments only. With a numpy that does not have the
private module, the public functions are used.

`eigh_generalized` and `expm` do the same for scipy.linalg.eigh(a, b) and
scipy.linalg.expm: the LAPACK driver and the Pade kernels those call, on the
same arrays, without the argument checks (scipy.linalg.expm of a 9 x 9 is about
20 us, its kernels 6 us). scipy is imported at their first call (0.2 s of
start-up that a controller without them does not pay).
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


def eigvalsh(a: np.ndarray) -> np.ndarray:
    """Eigenvalues of a symmetric float64 (n, n) from its lower triangle: numpy.linalg.eigvalsh, bit for bit."""
    if _umath_linalg is None:
        return np.linalg.eigvalsh(a)
    return _umath_linalg.eigvalsh_lo(a, signature="d->d")


_scipy_kernels: dict = {}


def _scipy(name: str):
    """A scipy function by name, imported at its first use."""
    if not _scipy_kernels:
        import scipy.linalg
        from scipy.linalg.lapack import dsygvd

        _scipy_kernels.update(expm=scipy.linalg.expm, eigh=scipy.linalg.eigh, dsygvd=dsygvd)
        try:
            from scipy.linalg._matfuncs_expm import pade_UV_calc, pick_pade_structure
            _scipy_kernels.update(pade_UV_calc=pade_UV_calc, pick_pade_structure=pick_pade_structure)
        except ImportError:  # pragma: no cover - a scipy without the private kernels
            pass
    return _scipy_kernels.get(name)


def eigh_generalized(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(w, V) with a V = b V diag(w), V^T b V = I: scipy.linalg.eigh(a, b) for float64 (n, n), bit for bit.

    The driver scipy chooses for it (LAPACK dsygvd, lower triangles), called directly. A b
    that is not positive definite raises numpy.linalg.LinAlgError, as scipy does.
    """
    w, v, info = _scipy("dsygvd")(a, b)  # its defaults: itype 1, jobz "V", uplo "L", scipy's arguments
    if info != 0:
        return _scipy("eigh")(a, b)  # scipy's own message for the failure
    return w, v


def expm(a: np.ndarray, work: np.ndarray, *, generic: bool = True) -> np.ndarray:
    """e^a: scipy.linalg.expm for a float64 (n, n), bit for bit, given a workspace of shape (5, n, n).

    The generic case of scipy.linalg.expm (Al-Mohy and Higham's scaling and squaring with
    Pade approximants, "A new scaling and squaring algorithm for the matrix exponential",
    SIAM J. Matrix Anal. Appl. 31(3), 2009) with no squaring: scipy's own kernels
    (pick_pade_structure, pade_UV_calc) on `work`, the result a view of ``work[0]`` valid
    until the next call with the same workspace. ``generic`` is the caller's word that `a`
    has entries both above and below its diagonal (scipy's generic case; the caller knows its
    matrix's structure); with ``generic=False``, or a norm that needs squaring (above about
    5.4), scipy.linalg.expm itself is called.
    """
    pick = _scipy("pick_pade_structure")
    if not generic or pick is None:
        return _scipy("expm")(a)
    work[0] = a
    m, s = pick(work)
    if s != 0 or m < 0 or _scipy("pade_UV_calc")(work, m) != 0:
        return _scipy("expm")(a)
    return work[0]
