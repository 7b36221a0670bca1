"""Admittance control with a force/torque sensor at the robot's base (seed 002).

Index: `corrected_stiffness`, `Admittance`.

The outer admittance loop turns the base force F_b into a position set-point
x_d; an inner PD position loop (eq. 7) tracks it. Law (13) uses the desired
stiffness K_d directly and ends with the stiffness of K_d in series with P
(eq. 17); law (18) replaces K_d by K_d P / (P - K_d) so that the series
combination is exactly K_d.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from scipy.linalg import expm

from cosim.controller import Controller, Param, Port


def corrected_stiffness(Kd: float, P: float) -> float:
    """Outer-loop stiffness that makes the closed loop's stiffness exactly Kd.

    Parameters
    ----------
    Kd : float
        Desired stiffness, N/m; must be below P.
    P : float
        Proportional gain of the inner PD position loop, N/m.

    Returns
    -------
    float
        K' = Kd P / (P - Kd), N/m, so that K' P / (K' + P) = Kd.

    Notes
    -----
    Implements the stiffness term of eq. (18) of seed 002.
    """
    if not Kd < P:
        raise ValueError(f"Kd = {Kd} N/m must be below P = {P} N/m for the corrected law (18)")
    return Kd * P / (P - Kd)


class Admittance(Controller):
    """One-DOF admittance control on a PD position loop, seed 002 Fig. 3.

    Ports
    -----
    inputs: x (m), v (m/s): measured position and velocity; F_b (N): base force.
    outputs: F (N): actuator force; x_d (m), v_d (m/s): admittance set-point.

    Notes
    -----
    Implements eq. (7) (PD with velocity feed-forward), eq. (13) (admittance
    (M_d - M) x_d'' + D_d x_d' + K_d (x_d - x_0) = F_b) and, with
    ``corrected: true``, eq. (18) of seed 002. The admittance ODE is
    discretised exactly for a zero-order-hold F_b (matrix exponential), so it
    holds for any period. The paper requires M_d > M (eq. 12); M_d < M is
    accepted and gives the unstable loop the paper warns of.
    """

    parameters = (
        Param("M", None, "kg", "mass the controller assumes for the robot (eq. 8)"),
        Param("Md", None, "kg", "desired inertia"),
        Param("Dd", None, "N.s/m", "desired damping"),
        Param("Kd", None, "N/m", "desired stiffness"),
        Param("P", None, "N/m", "PD position gain"),
        Param("D", None, "N.s/m", "PD velocity gain"),
        Param("x0", 0.0, "m", "virtual equilibrium position"),
        Param("corrected", False, "", "use the corrected law (18) instead of (13)"),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        m_a = float(p["Md"]) - float(p["M"])
        if m_a == 0.0:
            raise ValueError("Md must differ from M: the admittance inertia Md - M is zero (eq. 13)")
        Kd, P = float(p["Kd"]), float(p["P"])
        K = corrected_stiffness(Kd, P) if p["corrected"] else Kd
        self.P, self.D, self.x0 = P, float(p["D"]), float(p["x0"])
        # state (e, v_d) with e = x_d - x0:  e' = v_d,  v_d' = (F_b - Dd v_d - K e) / m_a
        A = np.array([[0.0, 1.0], [-K / m_a, -float(p["Dd"]) / m_a]])
        B = np.array([[0.0], [1.0 / m_a]])
        block = np.zeros((3, 3))
        block[:2, :2], block[:2, 2:] = A * dt, B * dt
        E = expm(block)
        self.Ad, self.Bd = E[:2, :2], E[:2, 2]
        self.state = np.zeros(2)
        self.inputs = (Port("x", 1, "m"), Port("v", 1, "m/s"), Port("F_b", 1, "N"))
        self.outputs = (Port("F", 1, "N"), Port("x_d", 1, "m"), Port("v_d", 1, "m/s"))

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, float]:
        e, v_d = self.state
        x_d = self.x0 + e
        F = -self.P * (inputs["x"] - x_d) - self.D * (inputs["v"] - v_d)
        self.state = self.Ad @ self.state + self.Bd * inputs["F_b"]
        return {"F": F, "x_d": x_d, "v_d": v_d}
