"""The straightforward controller steps, kept as the reference of the fast ones (issue 10).

Index: `RefOpSpace`, `RefAOB`, `ref_rls_update`, `RefTeleopMaster`, `RefTeleopSlave`, `RefHumanArm`, `RefDecentralized`, `ref_estimator_update`,
`RefCartesianAdmittance`.

Each class is the controller itself with `step` replaced by the step the
controller ran before it was optimised, verbatim (December 2026, commit
0cc239b): numpy on 3-vectors, a fresh array per intermediate, the
operational-space terms through `controllers.opspace._point_terms` and
`controllers.feedback_linearization`, the AOB's Kalman recursion
(`controllers.aob.riccati_step`) every step. `reset` is the controller's own,
so both versions share their parameters and design.
tests/test_controller_fast_paths.py drives a fast and a reference instance
with the same random inputs and compares every output.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from controllers.admittance import CartesianAdmittance, admittance_zoh, base_wrench, corrected_stiffness_matrix
from controllers.aob import AOB, riccati_step
from controllers.decentralized import Decentralized, payload_inertia, payload_sensitivity, triangular_profile
from controllers.feedback_linearization import linearizing_force
from controllers.human import HumanArm
from controllers.opspace import (
    OpSpace,
    _joint_space,
    _point_terms,
    null_space_projector,
    trocar_distance,
    trocar_projection,
)
from controllers.teleop import TeleopMaster, TeleopSlave, _port_value, coupling_force


class RefOpSpace(OpSpace):
    """`controllers.opspace.OpSpace` with its straightforward step (eq. 40-49 of seed 001).

    With ``null_control: aob`` the null robot's AOB is a `RefAOB` (the fast
    controller's is an `AOB`).
    """

    def _new_null_aob(self, dt: float):
        aob = RefAOB()
        aob.reset(self._null_aob_params, dt=dt)
        return aob

    def _reference(self, t: float, inputs: Mapping[str, Any], x: np.ndarray):
        """Desired position, velocity, acceleration of the task (m, m/s, m/s^2)."""
        if self.command == "x_des":
            return np.asarray(inputs["x_des"], dtype=float), np.asarray(inputs["v_des"], dtype=float), np.zeros(3)
        if self._x_target is None:
            self._x_target = x.copy()
        r, w = self.radius, self.omega
        c, s = np.cos(w * t), np.sin(w * t)
        x_d = self._x_target + r * np.array([c - 1.0, s, 0.0])
        v_d = r * w * np.array([-s, c, 0.0])
        a_d = -r * w * w * np.array([c, s, 0.0])
        return x_d, v_d, a_d

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        q = np.asarray(inputs["q"], dtype=float).reshape(-1)
        qd = np.asarray(inputs["qd"], dtype=float).reshape(-1)
        model, data = self.model, self.data
        M, v, g = _joint_space(model, data, q, qd, self.gravity)
        task = _point_terms(model, data, M, v, g, qd, frame_id=self.frame_id, offset=np.zeros(3), axes=(0, 1, 2))
        f_hat = np.asarray(inputs["f_hat"], dtype=float) if self.use_f_hat else np.zeros(3)
        out: dict[str, Any] = {"x": task.x, "xd": task.xd}
        if self.command == "f_star":
            f_t = np.asarray(inputs["f_star"], dtype=float)
        else:
            x_d, v_d, a_d = self._reference(t, inputs, task.x)
            f_t = a_d + self.K2 * (v_d - task.xd) + self.K1 * (x_d - task.x)
            out["x_des"] = x_d
        # linearizing_force takes the force ON the robot: -f_hat
        tau = task.J.T @ linearizing_force(task.Lambda, task.V, task.g, f_t, F_e_hat=-f_hat)
        tau_null = task.g_q - self.joint_damping * qd
        if self.trocar is not None:
            axes = self.null_axes
            p_init = data.oMf[self.frame_id].act(self.instrument_base)
            p_null, _ = trocar_projection(task.x, p_init, self.trocar)
            null = _point_terms(model, data, M, v, g, qd, frame_id=self.frame_id, offset=p_null - task.x, axes=axes)
            if self._null_aob is None:
                f_null = self.K1_null * (self.trocar[axes] - null.x[axes]) - self.K2_null * null.xd
            else:  # seed 001 Fig. 5: a position AOB per null axis
                e = null.x[axes] - self.trocar[axes]
                f_null = np.atleast_1d(np.asarray(
                    self._null_aob.step(t, {"x": e if e.size > 1 else float(e[0])})["a"], dtype=float))
            Lam_null = null.Lambda
            if self.null_inertia == "projected":
                Lam_null = np.linalg.inv(null.J @ np.linalg.solve(M, null_space_projector(task) @ null.J.T))
            F_null = linearizing_force(Lam_null, null.V, np.zeros(len(axes)), f_null, F_e_hat=-f_hat[axes])
            if self.compensate_induced:
                F_null = F_null - (task.Lambda @ f_t)[axes]  # eq. 48
            tau_null = tau_null + null.J.T @ F_null
            out["P_null"] = p_null
            out["d_tr"] = trocar_distance(task.x, p_init, self.trocar)
        out["tau"] = tau + null_space_projector(task) @ tau_null
        return out


def ref_rls_update(rls, f: np.ndarray, x: np.ndarray, in_contact: np.ndarray) -> np.ndarray:
    """`controllers.aob.StiffnessRLS.update` as it was: every axis at once, with einsums."""
    phi = np.ones((len(f), 2))
    phi[:, 0] = x
    Pphi = np.einsum("aij,aj->ai", rls.P, phi)
    gain = Pphi / (rls.forgetting + np.einsum("ai,ai->a", phi, Pphi))[:, None]
    err = f - np.einsum("ai,ai->a", phi, rls.theta)
    use = np.asarray(in_contact, dtype=bool)
    rls.theta += np.where(use[:, None], gain * err[:, None], 0.0)
    P_new = (rls.P - gain[:, :, None] * Pphi[:, None, :]) / rls.forgetting
    trace = P_new[:, 0, 0] + P_new[:, 1, 1]
    P_new *= np.minimum(1.0, rls.P_max / trace)[:, None, None]
    rls.P = np.where(use[:, None, None], P_new, rls.P)
    return rls.theta[:, 0]


class RefAOB(AOB):
    """`controllers.aob.AOB` with its straightforward step (eq. 28-40 of seed 000)."""

    def _ref_adapt_stiffness(self, f: np.ndarray, x: np.ndarray) -> None:
        """Eq. (61) and (65) of seed 000 for axes whose stiffness estimate moved."""
        contact = np.abs(f) > self.f_contact
        est = ref_rls_update(self.rls, f, x, contact)
        target = np.where(contact, np.clip(est, self.Ks_design, self.Ks_max), self.Ks_design)
        moved = np.abs(target - self.Ks_now) > self.adapt_tol * self.Ks_now
        if not np.any(moved):
            return
        self._rescale_design(np.where(moved, target, self.Ks_now))

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        n = self.n
        y = np.broadcast_to(np.asarray(inputs[self._y], dtype=float), (n,))
        if self.adapt:
            self._ref_adapt_stiffness(y, np.broadcast_to(np.asarray(inputs["x"], dtype=float), (n,)))
        # prediction with the augmented model and the command applied last step (eq. 28/31)
        pred = self._pred
        np.einsum("aij,aj->ai", self.Phi_n, self.x_hat, out=pred)
        pred += self.Gamma_n * self.u_prev[:, None]
        if self.online:
            self.K, self.P = riccati_step(self.P, self.Phi_n, self.C_a, self.Q, self.R)
        innovation = y - pred[:, 0]
        np.multiply(self.K, innovation[:, None], out=self.x_hat)
        self.x_hat += pred
        f_d = self.f_d if not self.f_d_input else np.broadcast_to(
            np.asarray(inputs[self._ref], dtype=float), (n,))
        r = self.L[:, 0] * f_d  # r = L_r1 f_d (Fig. 2)
        u = r - np.einsum("ai,ai->a", self.L, self.x_hat)  # eq. (30)
        self.u_prev[:] = u
        a = u - self.K2 * np.asarray(inputs["v"], dtype=float) if self.use_v else u.copy()
        F = self.mass * a + self.x_hat[:, 0] if self.mode == "force" else self.mass * a
        out: dict[str, Any] = {"a": a, "u": u.copy(), "F": F, self._hat: self.x_hat[:, 0].copy(),
                               "p_hat": self.x_hat[:, -1].copy()}
        if self.mode == "force":
            out["Ks_hat"] = self.Ks_now.copy()
        if n == 1:
            out = {k: float(v[0]) for k, v in out.items()}
        return out


class RefTeleopMaster(TeleopMaster):
    """`controllers.teleop.TeleopMaster` with its straightforward step (Fig. 3 of seed 001)."""

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        if self.reflect:
            f = np.asarray(inputs["f_s"], dtype=float)
        else:
            f = coupling_force(inputs["x_m"], inputs["x_s"], Kv=self.Kv, beta_p=self.beta_p)
        return {"F": _port_value(-self.beta_f * f, self.n)}


class RefTeleopSlave(TeleopSlave):
    """`controllers.teleop.TeleopSlave` with its straightforward step (Fig. 3 of seed 001)."""

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        f = coupling_force(inputs["x_m"], inputs["x_s"], Kv=self.Kv, beta_p=self.beta_p)
        F = f - self.B_s * np.asarray(inputs["v_s"], dtype=float)
        x_ref = self.beta_p * np.asarray(inputs["x_m"], dtype=float)
        return {"F": _port_value(F, self.n), "f": _port_value(f, self.n), "x_ref": _port_value(x_ref, self.n)}


class RefHumanArm(HumanArm):
    """`controllers.human.HumanArm` with its straightforward step."""

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        if self._multisine is not None:  # the band-limited intent damps relative to its velocity
            x_i, v_i = self._multisine(t)
            F = self.K_h * (x_i - np.asarray(inputs["x_m"], dtype=float)) + self.D_h * (
                v_i - np.asarray(inputs["v_m"], dtype=float))
            return {"F": _port_value(F, self.n), "x_i": _port_value(x_i, self.n)}
        x_i = self._intent(t)
        F = self.K_h * (x_i - np.asarray(inputs["x_m"], dtype=float)) - self.D_h * np.asarray(
            inputs["v_m"], dtype=float
        )
        return {"F": _port_value(F, self.n), "x_i": _port_value(x_i, self.n)}


def ref_estimator_update(theta: float, dP: np.ndarray, S: np.ndarray, *, gain: float, eps: float,
                         bounds: tuple[float, float]) -> float:
    """`controllers.decentralized.estimator_update` as it was (numpy.linalg.norm, numpy.clip)."""
    residual = dP - S * theta
    ss = float(S @ S)
    if np.linalg.norm(residual) < eps or ss == 0.0:
        return theta
    theta = theta + gain * float(S @ residual) / ss
    return float(np.clip(theta, bounds[0], bounds[1]))


class RefDecentralized(Decentralized):
    """`controllers.decentralized.Decentralized` with its straightforward step (eq. 15-19 of seed 004).

    The nominal trajectory, its pressures and the payload's inertia are the
    controller's as they were too (December 2026, commit a48e581): a second
    kinematics pass after Newton has converged, numpy.linalg.norm, a fresh
    payload inertia per call.
    """

    def set_payload(self, mass: float) -> None:
        self.model.inertias[self.model.njoints - 1] = self.base_inertia + payload_inertia(mass, self.payload_com)

    def _solve_ik(self, target: np.ndarray, q: np.ndarray, *, iterations: int = 10) -> np.ndarray:
        q = q.copy()
        for _ in range(iterations):
            err = target - self._tool(q)
            if np.linalg.norm(err) < 1e-10:
                break
            q[:3] += np.linalg.solve(self._arm_jacobian(q), err)
        if np.linalg.norm(target - self._tool(q)) > 1e-6:
            raise ValueError(f"the tool cannot reach {target.tolist()} m with joints 1-3 (Newton did not converge)")
        return q

    def nominal(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, sd, sdd = triangular_profile(t, self.T)
        d = self.B - self.A
        q = self._solve_ik(self.A + s * d, self._q_ik)
        self._q_ik = q
        J = self._arm_jacobian(q)
        v = np.zeros(self.n)
        v[:3] = np.linalg.solve(J, sd * d)
        pin.forwardKinematics(self.model, self.data, q, v, np.zeros(self.n))
        jdot_v = pin.getFrameClassicalAcceleration(self.model, self.data, self.fid, pin.LOCAL_WORLD_ALIGNED).linear
        a = np.zeros(self.n)
        a[:3] = np.linalg.solve(J, sdd * d - jdot_v)
        return q, v, a

    def nominal_pressure(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        P0 = pin.rnea(self.model, self.data, q, v, a)
        return np.array([(act.M * a[i] + act.B * v[i] + P0[i]) / act.disp for i, act in enumerate(self.actuators)])

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        n = self.n
        q, dq, p, P = (np.asarray(inputs[k], dtype=float).reshape(n) for k in ("q", "dq", "p", "P"))
        q0, v0, a0 = self.nominal(t)
        q1, v1, a1 = self.nominal(t + self.dt)
        self._q_ik = q0
        # nominal programmed control u0 (eq. 15's u0_i) under the estimated payload
        self.set_payload(self.theta)
        p0 = self.nominal_pressure(q0, v0, a0)
        p0_next = self.nominal_pressure(q1, v1, a1)
        self.set_payload(0.0)
        gains = self.schedule(self.theta) if self.adaptive else self.fixed_gains
        u = np.empty(n)
        for i, act in enumerate(self.actuators):
            c = 4.0 * act.beta / act.V_t
            p0_dot = (p0_next[i] - p0[i]) / self.dt
            u0 = (p0_dot / c + act.disp * v0[i] + act.K_ce * p0[i]) / act.K_q
            dx = np.array([q[i] - q0[i], dq[i] - v0[i], p[i] - p0[i]])
            u[i] = np.clip(u0 - gains[i] @ dx, -act.u_max, act.u_max)  # eq. (15) with N(u)
        if self.adaptive:  # eq. (18)-(19): model without payload, real state, nominal acceleration
            S = payload_sensitivity(self.model, self.data, q, dq, a0, self.payload_com)
            dP = P - pin.rnea(self.model, self.data0, q, dq, a0)
            self.theta = ref_estimator_update(self.theta, dP, S, gain=self.est_gain, eps=self.est_eps,
                                              bounds=self.bounds)
        return {"u": u, "q_nom": q0, "theta": self.theta}


class RefCartesianAdmittance(CartesianAdmittance):
    """`controllers.admittance.CartesianAdmittance` with its straightforward step (eq. 24-28 of seed 002).

    Verbatim as of commit f6048e7 (the step and its kinematics helpers; `admittance_zoh` and
    `corrected_stiffness_matrix` are that commit's again): six RNEA calls for the base wrenches,
    the frame placed by forwardKinematics before every use, scipy.linalg.eigh and expm.
    """

    def _inverse_kinematics(self, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        for _ in range(self.ik_iterations):
            err = x - self.task_pose(q)
            q = q + np.linalg.solve(self.task_jacobian(q), err)
        return q

    def _transport(self, p_ee: np.ndarray) -> np.ndarray:
        """J_b^-T, shape (n, 6): a base wrench about the root moved to the end-effector, task rows."""
        T = np.eye(6)
        px, py, pz = p_ee
        T[3:, :3] = -np.array([[0.0, -pz, py], [pz, 0.0, -px], [-py, px, 0.0]])  # m_p = m - p x f
        return T[self.rows, :]

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        import scipy.linalg  # lazy (see admittance_zoh); after the first step a dictionary look-up

        model, data, n = self.model, self.data, self.n
        q = np.array(inputs["q"], dtype=float).reshape(n)
        dq = np.array(inputs["dq"], dtype=float).reshape(n)
        F_b = np.array(inputs["F_b"], dtype=float).reshape(6)
        x = self.task_pose(q)
        if self.q_d is None:
            self.q_d = q.copy()
            if self.x0 is None:
                self.x0 = x.copy()
            self.s[:n] = x - self.x0
        x_d = self.x0 + self.s[:n]
        self.q_d = self._inverse_kinematics(x_d, self.q_d)
        J = self.task_jacobian(self.q_d)
        qd_dot = np.linalg.solve(J, self.s[n:])

        # inner loop, eq. (25): tau = P (q_d - q) + D (q_d' - q') + g(q)
        Mq = pin.crba(model, data, q)
        Mq = np.triu(Mq) + np.triu(Mq, 1).T
        w2, V = scipy.linalg.eigh(self.P, Mq)  # V^T M V = I, V^T P V = diag(w2)
        Q = Mq @ V
        D = Q @ np.diag(2.0 * self.zeta * np.sqrt(w2)) @ Q.T
        g = pin.computeGeneralizedGravity(model, data, q)
        tau = self.P @ (self.q_d - q) + D @ (qd_dot - dq) + g

        # outer loop, eq. (24)/(28) at (q_d, q_d')
        q_d = self.q_d
        Tb = self._transport(self._ee_position(q_d))
        W0 = base_wrench(model, data, q_d, self._zero, self._zero)  # = -g_b(q_d)
        Wv = base_wrench(model, data, q_d, qd_dot, self._zero)      # = -C_1 q_d' - g_b
        Mc = np.empty((6, n))
        for j in range(n):
            Mc[:, j] = -(base_wrench(model, data, q_d, self._zero, np.eye(n)[j]) - W0)
        Jinv = np.linalg.inv(J)
        Lc = Mc @ Jinv  # Lambda_c = M_c J^-1, eq. (21)
        Jdot_qdot = self._jdot_qdot(q_d, qd_dot)
        mu1_xdot = -(Wv - W0) - Lc @ Jdot_qdot  # mu_1 x_d' = (C_1 - M_c J^-1 J') q_d'
        Ma = self.Md - Tb @ Lc
        g_b = -W0 if self.g_b_at_q_d else -base_wrench(model, data, q, self._zero, self._zero)
        rhs = Tb @ (F_b + g_b + mu1_xdot)
        K = corrected_stiffness_matrix(self.Kd, self.P, J) if self.corrected else self.Kd
        Ad, Bd = admittance_zoh(Ma, self.Dd, K, self.dt)
        self.s = Ad @ self.s + Bd @ rhs

        k = 2 if self.planar else 3
        out = {"tau": tau, "p": x[:k], "p_d": x_d[:k]}
        if self.planar:
            out["phi"], out["phi_d"] = float(x[2]), float(x_d[2])
        return out

    def _ee_position(self, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.fid).translation.copy()

    def _jdot_qdot(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """J'(q, q') q' in task coordinates: the frame's classical acceleration at zero q''."""
        pin.forwardKinematics(self.model, self.data, q, v, self._zero)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.fid, pin.LOCAL_WORLD_ALIGNED)
        return acc.vector[self.rows]
