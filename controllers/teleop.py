"""Position-position teleoperation through a virtual coupling (seed 001, Fig. 3).

Index: `coupling_force`, `TeleopMaster`, `TeleopSlave`.

The master position x_m, scaled by beta_p, is compared with the slave
position x_s; the virtual coupling K_v turns the difference into the
force f = K_v (beta_p x_m - x_s) (seed 001 Fig. 3: f_i,t = K_v (beta_p x_p - X_t)).
The slave is driven by f (minus a local damping B_s v_s); the master feels f
scaled back by beta_f, with the sign that pulls it towards the slave. In
contact, at rest, the slave pushes the surface with f and the hand holding
the master feels beta_f f: the force scaling of the paper.

Two placements of the master's side, both position-forward:

- ``reflect: false`` (seed 001 Fig. 3, where the master station generates
  f): the master computes f itself, from its own x_m and the x_s it receives;
  the slave computes f from the x_m it receives and its own x_s. Each side
  uses the same `coupling_force`.
- ``reflect: true`` (force reflection, the classic master/slave split over
  UDP): the slave computes f and sends it back; the master feels the f it
  receives, scaled by beta_f. The round trip then closes a delayed loop of
  gain beta_f beta_p Kv on the master, which a long enough delay destabilises
  (docs/reproduction/notes.md, teleop_1dof).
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


def _floats(value: Any) -> list:
    """A port's array as plain floats (a 1-D float64 ndarray, the ports' type, without a conversion)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.ndim == 1:
        return value.tolist()
    return np.asarray(value, dtype=float).reshape(-1).tolist()


def _port_value(value: np.ndarray, n: int) -> np.ndarray | float:
    """Size-1 ports carry floats, larger ones 1-D arrays (cosim.controller)."""
    value = np.asarray(value, dtype=float)
    return float(value.reshape(-1)[0]) if n == 1 else value.reshape(n)


_COMMON = (
    Param("Kv", 1000.0, "N/m", "virtual coupling stiffness (seed 001 Sec. V: 1000 N/m)", at_least=0),
    Param("beta_p", 0.7, "", "position scaling master -> slave (seed 001 Sec. V: 0.7)", above=0),
    Param("n", 1, "", "number of axes (every port has this size)", integer=True, at_least=1, at_most=100),
)




class TeleopMaster(Controller):
    """Master side of the virtual coupling: the force fed back to the master.

    Ports
    -----
    reflect false: inputs x_m (n, m), master position; x_s (n, m), slave
    position as received. Output F (n, N), force applied to the master,
    -beta_f Kv (beta_p x_m - x_s).
    reflect true: input f_s (n, N), the slave's coupling force as received
    (`TeleopSlave` output ``f``). Output F (n, N) = -beta_f f_s; Kv and beta_p
    are the slave's business and unused here.

    Notes
    -----
    Implements the master side of Fig. 3 of seed 001 (f_i,t scaled back to the
    master station by beta_f), computed at the master (reflect false) or
    received from the slave (reflect true).
    """

    parameters = _COMMON + (
        Param("beta_f", 0.5, "", "force scaling slave -> master (seed 001 Sec. V: 0.5)", at_least=0),
        Param("reflect", False, "", "feel the slave's coupling force f_s as received, instead of "
                                    "computing it from x_m and the received x_s"),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.n = int(p["n"])
        self.Kv, self.beta_p, self.beta_f = float(p["Kv"]), float(p["beta_p"]), float(p["beta_f"])
        self.reflect = bool(p["reflect"])      # true or false: Controller.merged_params checks it
        if self.reflect:
            self.inputs = (Port("f_s", self.n, "N"),)
        else:
            self.inputs = (Port("x_m", self.n, "m"), Port("x_s", self.n, "m"))
        self.outputs = (Port("F", self.n, "N"),)
        self._F = np.zeros(self.n)
        self._out = {"F": self._F}

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """F = -beta_f f, in plain floats (`coupling_force`'s operations in its order, so the same bits:
        a few ufunc calls on 3 elements cost more than the arithmetic); the output array is reused."""
        Kv, beta_p, gain = self.Kv, self.beta_p, -self.beta_f
        if self.n == 1:
            f = inputs["f_s"] if self.reflect else Kv * (beta_p * inputs["x_m"] - inputs["x_s"])
            return {"F": float(gain * f)}
        F = self._F
        if self.reflect:
            for i, f in enumerate(_floats(inputs["f_s"])):
                F[i] = f * gain
        else:
            for i, (x_m, x_s) in enumerate(zip(_floats(inputs["x_m"]), _floats(inputs["x_s"]))):
                F[i] = Kv * (beta_p * x_m - x_s) * gain
        return self._out


class TeleopSlave(Controller):
    """Slave side of the virtual coupling: the force that drives the slave.

    Ports
    -----
    inputs: x_m (n, m): master position as received; x_s (n, m), v_s (n, m/s):
    slave position and velocity.
    outputs: F (n, N): force applied to the slave, Kv (beta_p x_m - x_s) - B_s v_s;
    f (n, N): the coupling force alone, Kv (beta_p x_m - x_s); x_ref (n, m):
    beta_p x_m, the position the coupling pulls the slave to (the reference of
    seed 001's RMS task errors, eq. 50).

    Notes
    -----
    Implements the slave side of Fig. 3 of seed 001, the coupling force f_i,t
    applied directly (a force-controlled slave); B_s is a local damping the
    paper's G(s) provides with K_2.
    """

    parameters = _COMMON + (
        Param("B_s", 60.0, "N.s/m", "slave damping (local velocity feedback)", at_least=0),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.n = int(p["n"])
        self.Kv, self.beta_p, self.B_s = float(p["Kv"]), float(p["beta_p"]), float(p["B_s"])
        self.inputs = (Port("x_m", self.n, "m"), Port("x_s", self.n, "m"), Port("v_s", self.n, "m/s"))
        self.outputs = (Port("F", self.n, "N"), Port("f", self.n, "N"), Port("x_ref", self.n, "m"))
        self._F, self._f, self._x_ref = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)
        self._out = {"F": self._F, "f": self._f, "x_ref": self._x_ref}

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """F = f - B_s v_s in plain floats (the reference's operations in its order); the output arrays are reused."""
        Kv, beta_p, B_s = self.Kv, self.beta_p, self.B_s
        if self.n == 1:
            f = Kv * (beta_p * inputs["x_m"] - inputs["x_s"])
            return {"F": float(f - B_s * inputs["v_s"]), "f": float(f), "x_ref": float(beta_p * inputs["x_m"])}
        f_out, F, x_ref = self._f, self._F, self._x_ref
        x_ms, x_ss, v_ss = _floats(inputs["x_m"]), _floats(inputs["x_s"]), _floats(inputs["v_s"])
        for i, (x_m, x_s, v_s) in enumerate(zip(x_ms, x_ss, v_ss)):
            f = Kv * (beta_p * x_m - x_s)
            f_out[i], F[i], x_ref[i] = f, f - B_s * v_s, beta_p * x_m
        return self._out
