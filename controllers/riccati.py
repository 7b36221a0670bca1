"""The controllers' Riccati designs: solved by python-control, then checked before use.

Index: `lqr`, `dlqr`, `dlqe`, `care_residual`, `dare_residual`, `RESIDUAL_TOL`.

python-control solves these through scipy's ``solve_continuous_are`` and
``solve_discrete_are``, which can return a matrix that does not solve its
equation, with no error, when the weights or the model span many decades. Two
cases found by fuzzing seed 000's AOB design (Ks 100 N/m, K2 80 1/s, tau 75 ms,
h 2 ms, Qii 1e-12, Qp 1e-3, R 85):
- Q11 = 1e10 gave a steady filter gain whose second entry was 0.56, where the
  Riccati recursion iterated to its fixed point gives 0.0025;
- Td = 1e-150 s gave an entry of -0.00087 where it converges to +0.0034.
Only scipy's balancing printed a numpy warning ("invalid value encountered in
cast"). Each function here solves with python-control and puts the solution back
into its equation. A relative residual above `RESIDUAL_TOL`, a solution that is
not finite, or the solver's own failure is one `cosim.controller.DesignError`. It
names the design and the parameters it was given, so a scenario's check refuses
them at their line. The solver's warnings (numpy's floating-point ones, scipy's
LinAlgWarning) are not printed: the residual decides.

The residual is relative to the largest entry of the equation's terms. A
backward-stable solve leaves about 1e-15 of it; the solutions above left 1e-3 and
0.73.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from cosim.controller import DesignError

#: the largest relative residual a solution may leave in its Riccati equation
RESIDUAL_TOL = 1e-8


def care_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray) -> float:
    """Relative residual of A^T S + S A - S B R^-1 B^T S + Q = 0 (the continuous LQR equation)."""
    AS = A.T @ S
    SBRBS = S @ B @ np.linalg.solve(R, B.T @ S)
    return _relative(AS + AS.T - SBRBS + Q, AS, SBRBS, Q)


def dare_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray) -> float:
    """Relative residual of A^T S A - S - A^T S B (R + B^T S B)^-1 B^T S A + Q = 0 (the discrete LQR
    equation; the steady Kalman filter's is this one for (A^T, C^T))."""
    ASA = A.T @ S @ A
    ASB = A.T @ S @ B
    gain = ASB @ np.linalg.solve(R + B.T @ S @ B, ASB.T)
    return _relative(ASA - S - gain + Q, ASA, S, gain, Q)


def _relative(residual: np.ndarray, *terms: np.ndarray) -> float:
    scale = max(float(np.max(np.abs(t))) for t in terms)
    size = float(np.max(np.abs(residual)))
    if not (math.isfinite(size) and math.isfinite(scale)):
        return math.inf
    return size / scale if scale > 0 else size


def lqr(A, B, Q, R, *, what: str, named: Mapping[str, object], fix: str) -> tuple[np.ndarray, np.ndarray]:
    """(K, S) of `control.lqr(A, B, Q, R)`, checked (`care_residual`); DesignError names `what` and `named`."""
    return _gain("lqr", care_residual, A, B, Q, R, design=_Design(what, named, fix))


def dlqr(A, B, Q, R, *, what: str, named: Mapping[str, object], fix: str) -> tuple[np.ndarray, np.ndarray]:
    """(K, S) of `control.dlqr(A, B, Q, R)`, checked (`dare_residual`); DesignError names `what` and `named`."""
    return _gain("dlqr", dare_residual, A, B, Q, R, design=_Design(what, named, fix))


def dlqe(A, C, Q, R, *, what: str, named: Mapping[str, object], fix: str) -> np.ndarray:
    """The a-priori covariance P of `control.dlqe(A, I, C, Q, R)` (process noise on every state),
    checked as the discrete equation of (A^T, C^T); DesignError names `what` and `named`."""
    design = _Design(what, named, fix)
    A, C, Q, R = design.matrices(A, C, Q, R)
    P = design.finite(design.solved("dlqe", A, np.eye(A.shape[0]), C, Q, R)[1])
    design.check(dare_residual, A.T, C.T, Q, R, P)
    return P


def _gain(name: str, residual_of, A, B, Q, R, *, design: "_Design") -> tuple[np.ndarray, np.ndarray]:
    """(K, S) of python-control's `name` (lqr or dlqr), each finite, S checked by `residual_of`."""
    A, B, Q, R = design.matrices(A, B, Q, R)
    K, S, _ = design.solved(name, A, B, Q, R)
    K, S = design.finite(K), design.finite(S)
    design.check(residual_of, A, B, Q, R, S)
    return K, S


@dataclass(frozen=True)
class _Design:
    """One design's name, parameters and fix, and the checks whose failure is its DesignError."""

    what: str
    named: Mapping[str, object]
    fix: str

    def error(self, how: str, detail: str = "") -> DesignError:
        """'<what> <how> for <the parameters><detail>', with the design's fix."""
        return DesignError(f"{self.what} {how} for {_listed(self.named)}{detail}", self.fix)

    def matrices(self, *arrays) -> list[np.ndarray]:
        """The arrays as 2-D float matrices; a DesignError if any entry is not finite (the model overflowed)."""
        out = [np.atleast_2d(np.asarray(a, dtype=float)) for a in arrays]
        if not all(np.all(np.isfinite(a)) for a in out):
            raise self.error("has a model that is not finite")
        return out

    def solved(self, name: str, *args: np.ndarray) -> tuple:
        """python-control's `name` on `args` (its three results); its failure as a DesignError."""
        import control  # lazy: a run whose designs are cached never imports python-control (1-2 s)

        try:   # the residual decides, not a warning from inside the solver (numpy's, scipy's LinAlgWarning)
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return getattr(control, name)(*args)
        except (ValueError, ArithmeticError) as exc:      # LinAlgError is a ValueError
            raise self.error("has no solution", f": the solver said {exc}") from exc

    def finite(self, x) -> np.ndarray:
        x = np.asarray(x)
        if not np.all(np.isfinite(x)):
            raise self.error("has no finite solution")
        return x

    def check(self, residual_of, *args: np.ndarray) -> None:
        """A DesignError unless `residual_of(*args)` is at most RESIDUAL_TOL (an overflow or a singular
        matrix in it counts as an infinite residual, without a warning)."""
        with np.errstate(all="ignore"):
            try:
                residual = residual_of(*args)
            except np.linalg.LinAlgError:
                residual = math.inf
        if not residual <= RESIDUAL_TOL:
            raise self.error("was not solved", f": the solver's answer leaves a relative residual of {residual:.2g} "
                                               f"in its Riccati equation (at most {RESIDUAL_TOL:g})")


def _listed(named: Mapping[str, object]) -> str:
    return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in named.items())
