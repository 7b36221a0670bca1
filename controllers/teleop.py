"""Position-position teleoperation through a virtual coupling (seed 001, Fig. 3).

Index: `coupling_force`, `TeleopMaster`, `TeleopSlave`.

The master position x_m, scaled by beta_p, is compared with the slave
position x_s; the virtual coupling K_v turns the difference into the
force f = K_v (beta_p x_m - x_s) (seed 001 Fig. 3: f_i,t = K_v (beta_p x_p - X_t)).
The slave is driven by f (minus a local damping B_s v_s); the master feels f
scaled back by beta_f, with the sign that pulls it towards the slave. In
contact, at rest, the slave pushes the surface with f and the hand holding
the master feels beta_f f: the force scaling of the paper.

Both sides compute f with the same `coupling_force`, each from the positions
it has (the other side's arrives through a link, possibly delayed).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from cosim.controller import Controller, Param, Port


def coupling_force(x_m: Any, x_s: Any, *, Kv: float, beta_p: float) -> np.ndarray | float:
    """Virtual-coupling force f = Kv (beta_p x_m - x_s).

    Parameters
    ----------
    x_m : float or array_like, shape (n,)
        Master position, m.
    x_s : float or array_like, shape (n,)
        Slave position, m.
    Kv : float
        Coupling stiffness, N/m.
    beta_p : float
        Position scaling from master to slave (dimensionless).

    Returns
    -------
    float or numpy.ndarray, shape (n,)
        Coupling force, N, acting on the slave (positive pulls the slave
        towards beta_p x_m).

    Notes
    -----
    Implements the virtual coupling K_v of Fig. 3 of seed 001 (the force
    f_i,t that the task-space controller tracks).
    """
    return Kv * (beta_p * np.asarray(x_m, dtype=float) - np.asarray(x_s, dtype=float))


def _port_value(value: np.ndarray, n: int) -> np.ndarray | float:
    """Size-1 ports carry floats, larger ones 1-D arrays (cosim.controller)."""
    value = np.asarray(value, dtype=float)
    return float(value.reshape(-1)[0]) if n == 1 else value.reshape(n)


_COMMON = (
    Param("Kv", 1000.0, "N/m", "virtual coupling stiffness (seed 001 Sec. V: 1000 N/m)"),
    Param("beta_p", 0.7, "", "position scaling master -> slave (seed 001 Sec. V: 0.7)"),
    Param("n", 1, "", "number of axes (every port has this size)"),
)


def _check_common(cls_name: str, p: Mapping[str, Any]) -> int:
    n = int(p["n"])
    if n < 1:
        raise ValueError(f"{cls_name}: n = {p['n']} axes; expected an integer >= 1")
    if float(p["Kv"]) < 0.0:
        raise ValueError(f"{cls_name}: Kv = {p['Kv']} N/m; expected a coupling stiffness >= 0")
    return n


class TeleopMaster(Controller):
    """Master side of the virtual coupling: the force fed back to the master.

    Ports
    -----
    inputs: x_m (n, m): master position; x_s (n, m): slave position as received.
    outputs: F (n, N): force applied to the master, -beta_f Kv (beta_p x_m - x_s).

    Notes
    -----
    Implements the master side of Fig. 3 of seed 001 (f_i,t scaled back to the
    master station by beta_f).
    """

    parameters = _COMMON + (
        Param("beta_f", 0.5, "", "force scaling slave -> master (seed 001 Sec. V: 0.5)"),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.n = _check_common("TeleopMaster", p)
        self.Kv, self.beta_p, self.beta_f = float(p["Kv"]), float(p["beta_p"]), float(p["beta_f"])
        self.inputs = (Port("x_m", self.n, "m"), Port("x_s", self.n, "m"))
        self.outputs = (Port("F", self.n, "N"),)

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        f = coupling_force(inputs["x_m"], inputs["x_s"], Kv=self.Kv, beta_p=self.beta_p)
        return {"F": _port_value(-self.beta_f * f, self.n)}


class TeleopSlave(Controller):
    """Slave side of the virtual coupling: the force that drives the slave.

    Ports
    -----
    inputs: x_m (n, m): master position as received; x_s (n, m), v_s (n, m/s):
    slave position and velocity.
    outputs: F (n, N): force applied to the slave, Kv (beta_p x_m - x_s) - B_s v_s;
    f (n, N): the coupling force alone, Kv (beta_p x_m - x_s).

    Notes
    -----
    Implements the slave side of Fig. 3 of seed 001, the coupling force f_i,t
    applied directly (a force-controlled slave); B_s is a local damping the
    paper's G(s) provides with K_2.
    """

    parameters = _COMMON + (
        Param("B_s", 60.0, "N.s/m", "slave damping (local velocity feedback)"),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.n = _check_common("TeleopSlave", p)
        self.Kv, self.beta_p, self.B_s = float(p["Kv"]), float(p["beta_p"]), float(p["B_s"])
        self.inputs = (Port("x_m", self.n, "m"), Port("x_s", self.n, "m"), Port("v_s", self.n, "m/s"))
        self.outputs = (Port("F", self.n, "N"), Port("f", self.n, "N"))

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        f = coupling_force(inputs["x_m"], inputs["x_s"], Kv=self.Kv, beta_p=self.beta_p)
        F = f - self.B_s * np.asarray(inputs["v_s"], dtype=float)
        return {"F": _port_value(F, self.n), "f": _port_value(f, self.n)}
