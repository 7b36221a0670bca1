/* phantom: the Phantom Premium 1.5 of seed 001 with its three revolute joints.
 *
 * Kinematics (Cavusoglu, Feygin and Tendick, "A critical study of the mechanical
 * and electrical properties of the PHANToM haptic interface and improvements for
 * high-performance control", Presence 11(6), 2002): joint 1 turns the base about
 * the vertical, joint 2 the upper arm (length l1), joint 3 the forearm (length l2,
 * driven through the device's parallelogram, so q3 is measured from the
 * horizontal); with the origin at the tip in the home pose q = 0,
 *
 *   A(q) = l1 cos q2 + l2 sin q3
 *   x = sin q1 A,   y = l2 - l2 cos q3 + l1 sin q2,   z = -l1 + cos q1 A
 *
 * (x to the user's right, y up, z towards the user, as in the source). The
 * Jacobian J = dp/dq and Jdot qd are written out below.
 *
 * Dynamics: the device's moving mass is lumped at the tip (m_tip, the apparent
 * mass the specification gives) together with the hand holding it (m_h), plus a
 * rotor and link inertia I_j about each joint; with m = m_tip + m_h,
 *
 *   (m J^T J + I_j 1) qdd = J^T (F_app + F_h - F_c v / max(|v|, v_eps)) - m J^T Jdot qd - b_j qd
 *
 * which is Lagrange's equation for a point mass at the tip and three rotors
 * (the centripetal and Coriolis terms of the point mass are m J^T Jdot qd).
 * F_app is F_fb saturated to |F| <= F_max, direction kept (the motors apply
 * J^T F_app); F_h is the hand's force (an input, from controllers.human).
 * Integrator: RK4 with the inputs held over the step.
 */
#include <math.h>
#include <string.h>
#include "cosim_model.h"

static const int VR_FFB[3] = {VR_F_fb_1, VR_F_fb_2, VR_F_fb_3};
static const int VR_FH[3] = {VR_F_h_1, VR_F_h_2, VR_F_h_3};
static const int VR_POS[3] = {VR_p_1, VR_p_2, VR_p_3};
static const int VR_VEL[3] = {VR_v_1, VR_v_2, VR_v_3};
static const int VR_Q[3] = {VR_q_1, VR_q_2, VR_q_3};
static const int VR_QD[3] = {VR_qd_1, VR_qd_2, VR_qd_3};
static const int VR_TAU[3] = {VR_tau_1, VR_tau_2, VR_tau_3};
static const int VR_FAPP[3] = {VR_F_applied_1, VR_F_applied_2, VR_F_applied_3};
static const int VR_ORIGIN[3] = {VR_origin_1, VR_origin_2, VR_origin_3};
static const int VR_Q0[3] = {VR_q0_1, VR_q0_2, VR_q0_3};

/* Tip position fk(q) (origin excluded), Jacobian J (row-major) and Jdot qd. */
static void kinematics(const ModelInstance *m, const double q[3], const double qd[3],
                       double p[3], double J[9], double Jdqd[3]) {
    double l1 = m->r[VR_l1], l2 = m->r[VR_l2];
    double s1 = sin(q[0]), c1 = cos(q[0]), s2 = sin(q[1]), c2 = cos(q[1]), s3 = sin(q[2]), c3 = cos(q[2]);
    double A = l1 * c2 + l2 * s3, Ad = -l1 * s2 * qd[1] + l2 * c3 * qd[2];
    p[0] = s1 * A;
    p[1] = l2 - l2 * c3 + l1 * s2;
    p[2] = -l1 + c1 * A;
    J[0] = c1 * A;  J[1] = -l1 * s1 * s2;  J[2] = l2 * s1 * c3;
    J[3] = 0.0;     J[4] = l1 * c2;        J[5] = l2 * s3;
    J[6] = -s1 * A; J[7] = -l1 * c1 * s2;  J[8] = l2 * c1 * c3;
    /* Jdot, row by row, times qd */
    double Jd[9];
    Jd[0] = -s1 * qd[0] * A + c1 * Ad;
    Jd[1] = -l1 * (c1 * qd[0] * s2 + s1 * c2 * qd[1]);
    Jd[2] = l2 * (c1 * qd[0] * c3 - s1 * s3 * qd[2]);
    Jd[3] = 0.0;
    Jd[4] = -l1 * s2 * qd[1];
    Jd[5] = l2 * c3 * qd[2];
    Jd[6] = -c1 * qd[0] * A - s1 * Ad;
    Jd[7] = -l1 * (-s1 * qd[0] * s2 + c1 * c2 * qd[1]);
    Jd[8] = l2 * (-s1 * qd[0] * c3 - c1 * s3 * qd[2]);
    for (int i = 0; i < 3; i++) Jdqd[i] = Jd[3 * i] * qd[0] + Jd[3 * i + 1] * qd[1] + Jd[3 * i + 2] * qd[2];
}

/* Saturated motor force F_app from F_fb; returns 1 when it saturated. */
static int applied(const ModelInstance *m, double F[3]) {
    for (int k = 0; k < 3; k++) F[k] = m->r[VR_FFB[k]];
    return model_saturate3(F, m->r[VR_F_max]);
}

/* Solve the symmetric positive definite 3x3 system M x = b (Cholesky). Returns 1 if M is not SPD. */
static int solve3(const double M[9], const double b[3], double x[3]) {
    double L[9] = {0};
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j <= i; j++) {
            double s = M[3 * i + j];
            for (int k = 0; k < j; k++) s -= L[3 * i + k] * L[3 * j + k];
            if (i == j) {
                if (!(s > 0.0)) return 1;
                L[3 * i + i] = sqrt(s);
            } else {
                L[3 * i + j] = s / L[3 * j + j];
            }
        }
    }
    double y[3];
    for (int i = 0; i < 3; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++) s -= L[3 * i + k] * y[k];
        y[i] = s / L[3 * i + i];
    }
    for (int i = 2; i >= 0; i--) {
        double s = y[i];
        for (int k = i + 1; k < 3; k++) s -= L[3 * k + i] * x[k];
        x[i] = s / L[3 * i + i];
    }
    return 0;
}

/* ds/dt for s = (q, qd) with F_app and F_h held. Returns 1 if the mass matrix is singular. */
static int deriv(const ModelInstance *m, const double s[6], const double Fa[3], const double Fh[3], double ds[6]) {
    double p[3], J[9], Jdqd[3], v[3], F[3], rhs[3], M[9];
    const double *q = s, *qd = s + 3;
    double mass = m->r[VR_m_tip] + m->r[VR_m_h];
    kinematics(m, q, qd, p, J, Jdqd);
    double speed = 0.0;
    for (int i = 0; i < 3; i++) {
        v[i] = J[3 * i] * qd[0] + J[3 * i + 1] * qd[1] + J[3 * i + 2] * qd[2];
        speed += v[i] * v[i];
    }
    speed = sqrt(speed);
    double fric = m->r[VR_F_c] / (speed > m->r[VR_v_eps] ? speed : m->r[VR_v_eps]);
    for (int i = 0; i < 3; i++) F[i] = Fa[i] + Fh[i] - fric * v[i] - mass * Jdqd[i];
    for (int j = 0; j < 3; j++) {
        rhs[j] = J[j] * F[0] + J[3 + j] * F[1] + J[6 + j] * F[2] - m->r[VR_b_j] * qd[j];
        for (int k = 0; k < 3; k++)
            M[3 * j + k] = mass * (J[j] * J[k] + J[3 + j] * J[3 + k] + J[6 + j] * J[6 + k]) + (j == k ? m->r[VR_I_j] : 0.0);
    }
    for (int i = 0; i < 3; i++) ds[i] = qd[i];
    return solve3(M, rhs, ds + 3);
}

static int check(ModelInstance *m) {
    if (!(m->r[VR_l1] > 0.0) || !(m->r[VR_l2] > 0.0)) {
        model_log(m, fmi2Error, "l1 and l2 must be positive lengths, got %g m and %g m", m->r[VR_l1], m->r[VR_l2]);
        return 1;
    }
    if (!(m->r[VR_m_tip] >= 0.0) || !(m->r[VR_m_h] >= 0.0) || !(m->r[VR_I_j] > 0.0) || !(m->r[VR_b_j] >= 0.0)) {
        model_log(m, fmi2Error, "m_tip, m_h and b_j must be >= 0 and I_j > 0");
        return 1;
    }
    if (!(m->r[VR_v_eps] > 0.0) || !(m->r[VR_F_c] >= 0.0) || !(m->r[VR_F_max] >= 0.0)) {
        model_log(m, fmi2Error, "v_eps must be positive, F_c and F_max >= 0");
        return 1;
    }
    if (m->i[VR_substeps] < 1) {
        model_log(m, fmi2Error, "substeps must be at least 1, got %d", m->i[VR_substeps]);
        return 1;
    }
    return 0;
}

/* p, v from the joint state (q, qd outputs). */
static void tip_outputs(ModelInstance *m) {
    double q[3], qd[3], p[3], J[9], Jdqd[3];
    for (int k = 0; k < 3; k++) {
        q[k] = m->r[VR_Q[k]];
        qd[k] = m->r[VR_QD[k]];
    }
    kinematics(m, q, qd, p, J, Jdqd);
    for (int i = 0; i < 3; i++) {
        m->r[VR_POS[i]] = m->r[VR_ORIGIN[i]] + p[i];
        m->r[VR_VEL[i]] = J[3 * i] * qd[0] + J[3 * i + 1] * qd[1] + J[3 * i + 2] * qd[2];
    }
}

int model_init(ModelInstance *m) {
    if (check(m)) return 1;
    for (int k = 0; k < 3; k++) {
        m->r[VR_Q[k]] = m->r[VR_Q0[k]];
        m->r[VR_QD[k]] = 0.0;
    }
    tip_outputs(m);
    return 0;
}

void model_outputs(ModelInstance *m) {
    double F[3], q[3], qd[3], p[3], J[9], Jdqd[3];
    m->i[VR_saturated] = applied(m, F);
    for (int k = 0; k < 3; k++) {
        q[k] = m->r[VR_Q[k]];
        qd[k] = m->r[VR_QD[k]];
        m->r[VR_FAPP[k]] = F[k];
    }
    kinematics(m, q, qd, p, J, Jdqd);
    for (int j = 0; j < 3; j++) m->r[VR_TAU[j]] = J[j] * F[0] + J[3 + j] * F[1] + J[6 + j] * F[2];
    tip_outputs(m);
}

int model_step(ModelInstance *m, double h) {
    if (check(m)) return 1;
    double Fa[3], Fh[3], s[6], k1[6], k2[6], k3[6], k4[6], tmp[6];
    double mass = m->r[VR_m_tip] + m->r[VR_m_h], reach = m->r[VR_l1] + m->r[VR_l2];
    /* fastest rate: the friction's regularised slope on the lightest tip mass, the joint damping */
    double m_eff = mass + m->r[VR_I_j] / (reach * reach);
    double rate = m->r[VR_F_c] / m->r[VR_v_eps] / m_eff + m->r[VR_b_j] / m->r[VR_I_j];
    int n = model_substeps(m, h, rate / 0.2, m->i[VR_substeps]);
    if (!n) return 1;
    double dt = h / n;
    applied(m, Fa);
    for (int k = 0; k < 3; k++) {
        Fh[k] = m->r[VR_FH[k]];
        s[k] = m->r[VR_Q[k]];
        s[3 + k] = m->r[VR_QD[k]];
    }
    for (int j = 0; j < n; j++) {
        int bad = deriv(m, s, Fa, Fh, k1);
        for (int i = 0; i < 6; i++) tmp[i] = s[i] + 0.5 * dt * k1[i];
        bad |= deriv(m, tmp, Fa, Fh, k2);
        for (int i = 0; i < 6; i++) tmp[i] = s[i] + 0.5 * dt * k2[i];
        bad |= deriv(m, tmp, Fa, Fh, k3);
        for (int i = 0; i < 6; i++) tmp[i] = s[i] + dt * k3[i];
        bad |= deriv(m, tmp, Fa, Fh, k4);
        if (bad) {
            model_log(m, fmi2Error, "the mass matrix is not positive definite at t = %g s (check m_tip, m_h, I_j)",
                      m->time + j * dt);
            return 1;
        }
        for (int i = 0; i < 6; i++) s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (int k = 0; k < 3; k++) {
        m->r[VR_Q[k]] = s[k];
        m->r[VR_QD[k]] = s[3 + k];
    }
    return 0;
}

void model_free(ModelInstance *m) { (void)m; }
