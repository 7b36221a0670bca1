/* hydraulic actuator: servovalve-controlled cylinder or vane motor, seed 004 eq. 1.
 *
 * The same source serves fmus/hydraulic_cylinder (x in m, tau in N, disp = piston
 * area in m^2) and fmus/hydraulic_vane (x in rad, tau in N.m, disp = vane
 * displacement in m^3/rad); fmus/hydraulic_vane/sources/model.c is a symbolic
 * link to this file. With state x = [x, v, p] (travel, rate, load pressure):
 *
 *   dx/dt = v
 *   dv/dt = (disp p - B v - P) / M
 *   dp/dt = (4 beta / V_t) (K_q N(u) - disp v - K_ce p)
 *   N(u)  = clamp(u, -u_max, u_max)
 *
 * which is eq. 1, dx/dt = A x + b N(u) + f P, with
 *   A = [[0, 1, 0], [0, -B/M, disp/M], [0, -4 beta disp/V_t, -4 beta K_ce/V_t]],
 *   b = [0, 0, 4 beta K_q / V_t],  f = [0, -1/M, 0].
 * mode 0 integrates all three states (load P = input P_load); mode 1 takes x and v
 * from the driven joint (inputs x_load, v_load) and integrates p only, so the
 * actuator couples to a robot FMU whose input is the joint force/torque tau.
 * Integrator: RK4, inputs held over the step, with enough sub-steps that
 * dt |lambda| <= 0.1 for the fastest eigenvalue bound (RK4 phase error below
 * 1e-5 per radian).
 */
#include <math.h>
#include "cosim_model.h"

static double sat(const ModelInstance *m) {
    double u = m->r[VR_u], um = m->r[VR_u_max];
    return u > um ? um : (u < -um ? -um : u);
}

static int check(ModelInstance *m) {
    const char *pos[] = {"disp", "M", "beta", "V_t", "u_max"};
    const int vr[] = {VR_disp, VR_M, VR_beta, VR_V_t, VR_u_max};
    for (int k = 0; k < 5; k++) {
        if (!(m->r[vr[k]] > 0.0)) {
            model_log(m, fmi2Error, "%s must be positive, got %g", pos[k], m->r[vr[k]]);
            return 1;
        }
    }
    if (m->r[VR_B] < 0.0 || m->r[VR_K_q] < 0.0 || m->r[VR_K_ce] < 0.0) {
        model_log(m, fmi2Error, "B, K_q and K_ce must be >= 0");
        return 1;
    }
    if (m->i[VR_mode] != 0 && m->i[VR_mode] != 1) {
        model_log(m, fmi2Error, "mode must be 0 (stand-alone) or 1 (coupled), got %d", m->i[VR_mode]);
        return 1;
    }
    if (m->i[VR_substeps] < 1) {
        model_log(m, fmi2Error, "substeps must be at least 1, got %d", m->i[VR_substeps]);
        return 1;
    }
    return 0;
}

int model_init(ModelInstance *m) {
    if (check(m)) return 1;
    if (m->i[VR_mode] == 0) {
        m->r[VR_x] = m->r[VR_x0];
        m->r[VR_v] = m->r[VR_v0];
    }
    m->r[VR_p] = m->r[VR_p0];
    /* model_step reads the inputs (x_load, v_load in mode 1) and its own states, never
     * the outputs model_outputs makes from them: fmi2DoStep need not make them first. */
    m->outputs_before_step = 0;
    return 0;
}

void model_outputs(ModelInstance *m) {
    if (m->i[VR_mode] == 1) {
        m->r[VR_x] = m->r[VR_x_load];
        m->r[VR_v] = m->r[VR_v_load];
    }
    m->r[VR_u_sat] = sat(m);
    m->r[VR_tau] = m->r[VR_disp] * m->r[VR_p] - m->r[VR_B] * m->r[VR_v];
}

/* Time derivative of s = (x, v, p); in mode 1 v is held and only p moves. */
static void deriv(const ModelInstance *m, const double s[3], double ds[3], int coupled) {
    double disp = m->r[VR_disp], c = 4.0 * m->r[VR_beta] / m->r[VR_V_t];
    ds[0] = coupled ? 0.0 : s[1];
    ds[1] = coupled ? 0.0 : (disp * s[2] - m->r[VR_B] * s[1] - m->r[VR_P_load]) / m->r[VR_M];
    ds[2] = c * (m->r[VR_K_q] * sat(m) - disp * s[1] - m->r[VR_K_ce] * s[2]);
}

int model_step(ModelInstance *m, double h) {
    if (check(m)) return 1;
    int coupled = m->i[VR_mode] == 1;
    double c = 4.0 * m->r[VR_beta] / m->r[VR_V_t], disp = m->r[VR_disp];
    /* Bound of the eigenvalue moduli: pressure pole, friction pole, hydraulic frequency. */
    double lam = c * m->r[VR_K_ce];
    if (!coupled) lam += m->r[VR_B] / m->r[VR_M] + sqrt(c * disp * disp / m->r[VR_M]);
    int n = model_substeps(m, h, lam / 0.1, m->i[VR_substeps]);
    if (!n) return 1;
    double dt = h / n;
    /* mode 1: x and v are the joint's (the inputs model_outputs copies into x, v) */
    double s[3] = {m->r[coupled ? VR_x_load : VR_x], m->r[coupled ? VR_v_load : VR_v], m->r[VR_p]};
    double k1[3], k2[3], k3[3], k4[3], t[3];
    for (int j = 0; j < n; j++) {
        deriv(m, s, k1, coupled);
        for (int i = 0; i < 3; i++) t[i] = s[i] + 0.5 * dt * k1[i];
        deriv(m, t, k2, coupled);
        for (int i = 0; i < 3; i++) t[i] = s[i] + 0.5 * dt * k2[i];
        deriv(m, t, k3, coupled);
        for (int i = 0; i < 3; i++) t[i] = s[i] + dt * k3[i];
        deriv(m, t, k4, coupled);
        for (int i = 0; i < 3; i++) s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    if (!coupled) {
        m->r[VR_x] = s[0];
        m->r[VR_v] = s[1];
    }
    m->r[VR_p] = s[2];
    return 0;
}

void model_free(ModelInstance *m) { (void)m; }
