/* haptic: a 3-DOF Cartesian haptic master held by a human arm (seed 001's Phantom 1.5).
 *
 * The tip (device apparent mass m_d) and the hand and arm holding it (m_h) move
 * together; per axis k, with p the tip position and v its velocity:
 *
 *   (m_d + m_h) dv/dt = F_app + F_h + F_ws - b_d v - F_c v / max(|v|, v_eps)
 *   F_app = F_fb                         if |F_fb| <= F_max
 *         = F_fb F_max / |F_fb|          otherwise (direction kept, magnitude saturated)
 *   F_h   = K_h (x_d - p) + B_h (dx_d/dt - v)     the human arm's impedance
 *   F_ws  = -max(0, K_ws e + D_ws de/dt) on the side a workspace bound is passed by e > 0
 *
 * x_d(t) is the intent: hold at center, linear interpolation between waypoints,
 * a circle or a figure-eight (Lissajous 1:2) in one coordinate plane. The state
 * starts on the intent, p(0) = x_d(0), v(0) = dx_d/dt(0), so a run starts without
 * a jump. Friction acts on the speed |v| (vector), not per axis. Integrator: RK4
 * with the inputs held over the step and enough sub-steps that dt w <= 0.2 for
 * the stiffest spring (mechanical stop plus arm).
 */
#include <math.h>
#include <string.h>
#include "cosim_model.h"

static const int VR_FFB[3] = {VR_F_fb_1, VR_F_fb_2, VR_F_fb_3};
static const int VR_POS[3] = {VR_p_1, VR_p_2, VR_p_3};
static const int VR_VEL[3] = {VR_v_1, VR_v_2, VR_v_3};
static const int VR_FAPP[3] = {VR_F_applied_1, VR_F_applied_2, VR_F_applied_3};
static const int VR_FH[3] = {VR_F_h_1, VR_F_h_2, VR_F_h_3};
static const int VR_XD[3] = {VR_x_d_1, VR_x_d_2, VR_x_d_3};
static const int VR_WSC[3] = {VR_ws_center_1, VR_ws_center_2, VR_ws_center_3};
static const int VR_WSS[3] = {VR_ws_size_1, VR_ws_size_2, VR_ws_size_3};
static const int VR_CEN[3] = {VR_center_1, VR_center_2, VR_center_3};
static const int VR_WPT[4] = {VR_wp_t_1, VR_wp_t_2, VR_wp_t_3, VR_wp_t_4};
static const int VR_WP[4][3] = {{VR_wp1_1, VR_wp1_2, VR_wp1_3}, {VR_wp2_1, VR_wp2_2, VR_wp2_3},
                                {VR_wp3_1, VR_wp3_2, VR_wp3_3}, {VR_wp4_1, VR_wp4_2, VR_wp4_3}};

static const double TWO_PI = 6.283185307179586;

/* The intended position xd and velocity vd at time t. */
static void intent(const ModelInstance *m, double t, double xd[3], double vd[3]) {
    int mode = m->i[VR_intent];
    for (int k = 0; k < 3; k++) {
        xd[k] = m->r[VR_CEN[k]];
        vd[k] = 0.0;
    }
    if (mode == 2 || mode == 3) {
        int a = model_index(m->i[VR_plane], 3), b = (a + 1) % 3;  /* 0: x-y, 1: y-z, 2: z-x */
        if (a < 0) {
            for (int k = 0; k < 3; k++) xd[k] = NAN;
            return;
        }
        double r = m->r[VR_radius], w = TWO_PI / m->r[VR_period], s = w * t;
        if (mode == 2) {
            xd[a] += r * cos(s);
            xd[b] += r * sin(s);
            vd[a] = -r * w * sin(s);
            vd[b] = r * w * cos(s);
        } else {
            xd[a] += r * sin(s);
            xd[b] += 0.5 * r * sin(2.0 * s);
            vd[a] = r * w * cos(s);
            vd[b] = r * w * cos(2.0 * s);
        }
    } else if (mode == 1) {
        int n = m->i[VR_n_wp], j = 0;
        if (model_index(n - 1, 4) < 0) {
            for (int k = 0; k < 3; k++) xd[k] = NAN;
            return;
        }
        if (t <= m->r[VR_WPT[0]] || n == 1) {
            for (int k = 0; k < 3; k++) xd[k] = m->r[VR_WP[0][k]];
            return;
        }
        while (j + 1 < n && t > m->r[VR_WPT[j + 1]]) j++;
        if (j + 1 >= n) {
            for (int k = 0; k < 3; k++) xd[k] = m->r[VR_WP[n - 1][k]];
            return;
        }
        double t0 = m->r[VR_WPT[j]], t1 = m->r[VR_WPT[j + 1]], f = (t - t0) / (t1 - t0);
        for (int k = 0; k < 3; k++) {
            double x0 = m->r[VR_WP[j][k]], x1 = m->r[VR_WP[j + 1][k]];
            xd[k] = x0 + f * (x1 - x0);
            vd[k] = (x1 - x0) / (t1 - t0);
        }
    }
}

/* Saturated device force F_app from F_fb; returns 1 when it saturated. */
static int applied(const ModelInstance *m, double F[3]) {
    for (int k = 0; k < 3; k++) F[k] = m->r[VR_FFB[k]];
    return model_saturate3(F, m->r[VR_F_max]);
}

static void human(const ModelInstance *m, double t, const double s[6], double Fh[3]) {
    double xd[3], vd[3];
    intent(m, t, xd, vd);
    for (int k = 0; k < 3; k++)
        Fh[k] = m->r[VR_K_h] * (xd[k] - s[k]) + m->r[VR_B_h] * (vd[k] - s[3 + k]);
}

/* ds/dt for s = (p, v) at time t with F_app held. */
static void deriv(const ModelInstance *m, double t, const double s[6], const double Fa[3], double ds[6]) {
    double Fh[3], speed = 0.0, mass = m->r[VR_m_d] + m->r[VR_m_h];
    human(m, t, s, Fh);
    for (int k = 0; k < 3; k++) speed += s[3 + k] * s[3 + k];
    speed = sqrt(speed);
    double fric = m->r[VR_F_c] / (speed > m->r[VR_v_eps] ? speed : m->r[VR_v_eps]);
    for (int k = 0; k < 3; k++) {
        double x = s[k], v = s[3 + k], F = Fa[k] + Fh[k] - m->r[VR_b_d] * v - fric * v;
        double hi = m->r[VR_WSC[k]] + 0.5 * m->r[VR_WSS[k]], lo = hi - m->r[VR_WSS[k]];
        if (x > hi) {
            double f = m->r[VR_K_ws] * (x - hi) + m->r[VR_D_ws] * v;
            F -= f > 0.0 ? f : 0.0;
        } else if (x < lo) {
            double f = m->r[VR_K_ws] * (lo - x) - m->r[VR_D_ws] * v;
            F += f > 0.0 ? f : 0.0;
        }
        ds[k] = v;
        ds[3 + k] = F / mass;
    }
}

static int check(ModelInstance *m) {
    if (!(m->r[VR_m_d] + m->r[VR_m_h] > 0.0)) {
        model_log(m, fmi2Error, "m_d + m_h must be positive");
        return 1;
    }
    if (m->i[VR_intent] < 0 || m->i[VR_intent] > 3 || m->i[VR_plane] < 0 || m->i[VR_plane] > 2) {
        model_log(m, fmi2Error, "intent must be 0..3 and plane 0..2, got %d and %d", m->i[VR_intent], m->i[VR_plane]);
        return 1;
    }
    if (!(m->r[VR_period] > 0.0) || !(m->r[VR_v_eps] > 0.0) || m->r[VR_F_max] < 0.0) {
        model_log(m, fmi2Error, "period and v_eps must be positive and F_max >= 0");
        return 1;
    }
    int n = m->i[VR_n_wp];
    if (n < 1 || n > 4) {
        model_log(m, fmi2Error, "n_wp must be 1..4, got %d", n);
        return 1;
    }
    for (int j = 0; j + 1 < n; j++) {
        if (!(m->r[VR_WPT[j + 1]] > m->r[VR_WPT[j]])) {
            model_log(m, fmi2Error, "waypoint times must increase: wp_t[%d] = %g s, wp_t[%d] = %g s",
                      j + 1, m->r[VR_WPT[j]], j + 2, m->r[VR_WPT[j + 1]]);
            return 1;
        }
    }
    if (m->i[VR_substeps] < 1) {
        model_log(m, fmi2Error, "substeps must be at least 1, got %d", m->i[VR_substeps]);
        return 1;
    }
    return 0;
}

int model_init(ModelInstance *m) {
    if (check(m)) return 1;
    double xd[3], vd[3];
    intent(m, m->time, xd, vd);
    for (int k = 0; k < 3; k++) {
        m->r[VR_POS[k]] = xd[k];
        m->r[VR_VEL[k]] = vd[k];
    }
    return 0;
}

void model_outputs(ModelInstance *m) {
    double F[3], s[6], Fh[3], xd[3], vd[3];
    m->i[VR_saturated] = applied(m, F);
    for (int k = 0; k < 3; k++) {
        m->r[VR_FAPP[k]] = F[k];
        s[k] = m->r[VR_POS[k]];
        s[3 + k] = m->r[VR_VEL[k]];
    }
    human(m, m->time, s, Fh);
    intent(m, m->time, xd, vd);
    for (int k = 0; k < 3; k++) {
        m->r[VR_FH[k]] = Fh[k];
        m->r[VR_XD[k]] = xd[k];
    }
}

int model_step(ModelInstance *m, double h) {
    if (check(m)) return 1;
    double Fa[3], s[6], k1[6], k2[6], k3[6], k4[6], tmp[6];
    double mass = m->r[VR_m_d] + m->r[VR_m_h];
    double w = sqrt((m->r[VR_K_ws] + m->r[VR_K_h]) / mass)
               + (m->r[VR_D_ws] + m->r[VR_B_h] + m->r[VR_b_d] + m->r[VR_F_c] / m->r[VR_v_eps]) / mass;
    int n = model_substeps(m, h, w / 0.2, m->i[VR_substeps]);
    if (!n) return 1;
    double dt = h / n;
    applied(m, Fa);
    for (int k = 0; k < 3; k++) {
        s[k] = m->r[VR_POS[k]];
        s[3 + k] = m->r[VR_VEL[k]];
    }
    for (int j = 0; j < n; j++) {
        double t = m->time + j * dt;
        deriv(m, t, s, Fa, k1);
        for (int i = 0; i < 6; i++) tmp[i] = s[i] + 0.5 * dt * k1[i];
        deriv(m, t + 0.5 * dt, tmp, Fa, k2);
        for (int i = 0; i < 6; i++) tmp[i] = s[i] + 0.5 * dt * k2[i];
        deriv(m, t + 0.5 * dt, tmp, Fa, k3);
        for (int i = 0; i < 6; i++) tmp[i] = s[i] + dt * k3[i];
        deriv(m, t + dt, tmp, Fa, k4);
        for (int i = 0; i < 6; i++) s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (int k = 0; k < 3; k++) {
        m->r[VR_POS[k]] = s[k];
        m->r[VR_VEL[k]] = s[3 + k];
    }
    return 0;
}

void model_free(ModelInstance *m) { (void)m; }
