/* robot: a serial rigid-body robot of n 1-DOF joints (revolute or prismatic).
 *
 * The kinematic and inertial data come from resources/model.txt, written at
 * build time by cosim.models.model_text from a pinocchio model (docs/fmus.md).
 * Conventions are pinocchio's: a spatial motion is (linear, angular), a
 * spatial force (force, torque); each joint i has a frame whose placement in
 * its parent joint's frame is place[i] * M_J(q_i); body data are expressed in
 * the joint frame; the base frame is pinocchio's universe frame.
 *
 * Forward dynamics: Featherstone's articulated-body algorithm (ABA, R.
 * Featherstone, Rigid Body Dynamics Algorithms, 2008, Table 7.1), in the
 * link frames, gravity as a fictitious base acceleration a_0 = -g.
 * Sensors: a recursive Newton-Euler pass (RNEA) with the accelerations from
 * ABA gives the force every joint transmits; the base sensor reads minus the
 * force transmitted through joint 1 (the wrench the robot exerts on its
 * mounting, seed 002 eq. 5-6), the wrist sensor the wrench that the tool
 * side (payload and environment) exerts on the last link.
 *
 * Integrator: classical fourth-order Runge-Kutta on (q, qd), `substeps`
 * equal sub-steps per communication step, inputs held constant over the step
 * (zero-order hold; F_ext held constant in the base frame). RK4 is not
 * symplectic: its energy error per unit time shrinks like dt^4, so a
 * conservative robot slowly loses (or gains) energy; docs/fmus.md gives the
 * drift measured on the PUMA 560.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cosim_model.h"

/* The number of joints follows from the contiguous value references of the
 * generated model description (cosim.models.robot_model_description). */
#define NJ (VR_qd_1 - VR_q_1)
#define MODEL_TEXT_VERSION 1

typedef struct { double R[9]; double p[3]; } SE3;  /* x_parent = R x_child + p */

typedef struct {
    /* model (constant after model_init) */
    int prismatic[NJ];
    double axis[NJ][3];
    int ak[NJ];                /* k if axis is exactly +e_k (k = 0, 1, 2), else -1 */
    int xk[NJ];                /* k if X[i].R is a rotation about e_k (ak[i] = k and place[i].R = I), else -1 */
    SE3 place[NJ];
    double mass[NJ], com[NJ][3], Ic[NJ][9];
    SE3 tool;
    /* state */
    double q[NJ], qd[NJ];
    double noise[12];          /* standard normal draws for F_wrist, F_base */
    uint64_t rng;
    /* workspace */
    double I[NJ][36];          /* spatial inertia in the joint frame, payload included on the last link */
    double Ip[36];             /* payload's spatial inertia in the last joint frame */
    double payload[4];         /* m_payload, c_payload that I and Ip were computed from */
    int inertias_valid;
    double tau[NJ];            /* effective joint force: limited input minus friction */
    SE3 X[NJ], oM[NJ];         /* joint frame in parent frame; in base frame */
    double v[NJ][6], c[NJ][6], a[NJ][6], IA[NJ][36], pA[NJ][6], U[NJ][6], D[NJ], u[NJ];
    double b[NJ][6], t[NJ][6], invD[NJ];  /* bias forces v x* I v; Ia c; 1 / D */
    int motion_at_state;       /* the (q, qd) passes above hold for (r->q, r->qd), poses included */
    double fext[6];            /* external wrench in the last joint frame */
    double f[NJ][6];           /* force transmitted through joint i, joint i frame */
    double qdd[NJ];
} Robot;

/* ------------------------------------------------------------------ 3-vectors, SE3 */

static void cross(const double a[3], const double b[3], double out[3]) {
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    out[0] = x; out[1] = y; out[2] = z;
}

static void mat3_vec(const double R[9], const double x[3], double y[3]) {
    double a = R[0] * x[0] + R[1] * x[1] + R[2] * x[2];
    double b = R[3] * x[0] + R[4] * x[1] + R[5] * x[2];
    double c = R[6] * x[0] + R[7] * x[1] + R[8] * x[2];
    y[0] = a; y[1] = b; y[2] = c;
}

static void mat3T_vec(const double R[9], const double x[3], double y[3]) {
    double a = R[0] * x[0] + R[3] * x[1] + R[6] * x[2];
    double b = R[1] * x[0] + R[4] * x[1] + R[7] * x[2];
    double c = R[2] * x[0] + R[5] * x[1] + R[8] * x[2];
    y[0] = a; y[1] = b; y[2] = c;
}

static void se3_mul(const SE3 *A, const SE3 *B, SE3 *out) {  /* out = A * B */
    SE3 r;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            r.R[3 * i + j] = A->R[3 * i] * B->R[j] + A->R[3 * i + 1] * B->R[3 + j] + A->R[3 * i + 2] * B->R[6 + j];
    mat3_vec(A->R, B->p, r.p);
    for (int i = 0; i < 3; i++) r.p[i] += A->p[i];
    *out = r;
}

/* Rotations about a coordinate axis. A joint whose axis is exactly +e_k and
 * whose placement rotation is exactly the identity (every joint of the
 * built-in models but the PUMA's) has X.R = R_k(q): R[k][k] = 1 and the rest
 * of row and column k zero. The *_k products below take k (or -1 for a full
 * R) and skip those structural zeros and the unit entry; each remaining term
 * is multiplied and added in the order of the full product, so the result is
 * the full product's to the last bit: x + 0 y = x and 1 x = x for finite y,
 * except that a zero result may change sign (-0 + 0 = +0). */

/* Each product is written once for an axis k with i < j the two other
 * indices (the plane the rotation turns), inlined for the three axes with
 * constant indices (BY_AXIS), so that the compiler sees fixed offsets. */
#define INLINE static inline __attribute__((always_inline))
#define BY_AXIS(k, f, ...)                    \
    switch (k) {                              \
    case 0: f(0, 1, 2, __VA_ARGS__); break;   \
    case 1: f(1, 0, 2, __VA_ARGS__); break;   \
    default: f(2, 0, 1, __VA_ARGS__); break;  \
    }

INLINE void rot_vec(int k, int i, int j, const double R[9], const double x[3], double y[3]) {  /* y = R x */
    double a = R[3 * i + i] * x[i] + R[3 * i + j] * x[j];
    double b = R[3 * j + i] * x[i] + R[3 * j + j] * x[j];
    y[k] = x[k]; y[i] = a; y[j] = b;
}

INLINE void rotT_vec(int k, int i, int j, const double R[9], const double x[3], double y[3]) {  /* y = R^T x */
    double a = R[3 * i + i] * x[i] + R[3 * j + i] * x[j];
    double b = R[3 * i + j] * x[i] + R[3 * j + j] * x[j];
    y[k] = x[k]; y[i] = a; y[j] = b;
}

INLINE void mul_rot(int k, int i, int j, const SE3 *A, const SE3 *B, SE3 *r) {  /* r->R = A.R B.R */
    for (int a = 0; a < 3; a++) {
        const double *Aa = A->R + 3 * a;
        r->R[3 * a + k] = Aa[k];
        r->R[3 * a + i] = Aa[i] * B->R[3 * i + i] + Aa[j] * B->R[3 * j + i];
        r->R[3 * a + j] = Aa[i] * B->R[3 * i + j] + Aa[j] * B->R[3 * j + j];
    }
}

static void mat3_vec_k(const double R[9], int k, const double x[3], double y[3]) {  /* y = R x */
    if (k < 0) mat3_vec(R, x, y);
    else BY_AXIS(k, rot_vec, R, x, y)
}

static void mat3T_vec_k(const double R[9], int k, const double x[3], double y[3]) {  /* y = R^T x */
    if (k < 0) mat3T_vec(R, x, y);
    else BY_AXIS(k, rotT_vec, R, x, y)
}

/* out = A * B with B.R a rotation about e_k (k >= 0) */
static void se3_mul_k(const SE3 *A, const SE3 *B, int k, SE3 *out) {
    SE3 r;
    BY_AXIS(k, mul_rot, A, B, &r)
    mat3_vec(A->R, B->p, r.p);
    for (int a = 0; a < 3; a++) r.p[a] += A->p[a];
    *out = r;
}

/* motion from parent to child coordinates: m_child = X^-1 m_parent (k: X.R about e_k, or -1) */
static void motion_inv(const SE3 *X, int k, const double mp[6], double mc[6]) {
    double t[3];
    cross(X->p, mp + 3, t);
    for (int i = 0; i < 3; i++) t[i] = mp[i] - t[i];
    mat3T_vec_k(X->R, k, t, mc);
    mat3T_vec_k(X->R, k, mp + 3, mc + 3);
}

/* force from child to parent coordinates: f_parent = X^* f_child (k: X.R about e_k, or -1) */
static void force_act(const SE3 *X, int k, const double fc[6], double fp[6]) {
    double t[3];
    mat3_vec_k(X->R, k, fc, fp);
    mat3_vec_k(X->R, k, fc + 3, fp + 3);
    cross(X->p, fp, t);
    for (int i = 0; i < 3; i++) fp[3 + i] += t[i];
}

/* force from parent to child coordinates */
static void force_inv(const SE3 *X, const double fp[6], double fc[6]) {
    double t[3];
    cross(X->p, fp, t);
    for (int i = 0; i < 3; i++) t[i] = fp[3 + i] - t[i];
    mat3T_vec(X->R, fp, fc);
    mat3T_vec(X->R, t, fc + 3);
}

/* spatial cross products: motion x motion and motion x* force */
static void cross_m(const double v[6], const double m[6], double out[6]) {
    double a[3], b[3];
    cross(v + 3, m, a);
    cross(v, m + 3, b);
    for (int i = 0; i < 3; i++) out[i] = a[i] + b[i];
    cross(v + 3, m + 3, out + 3);
}

static void cross_f(const double v[6], const double f[6], double out[6]) {
    double a[3], b[3];
    cross(v + 3, f, out);
    cross(v + 3, f + 3, a);
    cross(v, f, b);
    for (int i = 0; i < 3; i++) out[3 + i] = a[i] + b[i];
}

/* out = x times (w e_k), from cross() with y's zero components dropped (see mat3_vec_k) */
static void cross_axis(const double x[3], int k, double w, double out[3]) {
    switch (k) {
    case 0: out[0] = 0.0; out[1] = x[2] * w; out[2] = -(x[1] * w); break;
    case 1: out[0] = -(x[2] * w); out[1] = 0.0; out[2] = x[0] * w; break;
    default: out[0] = x[1] * w; out[1] = -(x[0] * w); out[2] = 0.0; break;
    }
}

/* cross_m(v, S_i w) for joint i's axis exactly +e_k (r->ak): the terms with
 * the joint motion's five zeros dropped */
static void cross_m_axis(const double v[6], int prismatic, int k, double w, double out[6]) {
    if (prismatic) {                     /* S w = (w e_k, 0) */
        cross_axis(v + 3, k, w, out);
        out[3] = out[4] = out[5] = 0.0;
    } else {                             /* S w = (0, w e_k) */
        cross_axis(v, k, w, out);
        cross_axis(v + 3, k, w, out + 3);
    }
}

/* y = I x for a body's spatial inertia I (add_inertia): its upper-left block
 * is m times the identity and its off-diagonal blocks are m [c]x with a zero
 * diagonal, so 12 of the 36 entries are structural zeros, dropped (see
 * mat3_vec_k; the sum otherwise in mat6_vec's order) */
static void body_inertia_vec(const double I[36], const double x[6], double y[6]) {
    double r[6];
    for (int i = 0; i < 3; i++) {
        const double *row = I + 6 * i;
        double s = row[i] * x[i];
        for (int j = 3; j < 6; j++)
            if (j != i + 3) s += row[j] * x[j];
        r[i] = s;
    }
    for (int i = 3; i < 6; i++) {
        const double *row = I + 6 * i;
        double s = 0.0;
        int first = 1;
        for (int j = 0; j < 6; j++) {
            if (j == i - 3) continue;
            if (first) { s = row[j] * x[j]; first = 0; }
            else s += row[j] * x[j];
        }
        r[i] = s;
    }
    memcpy(y, r, sizeof r);
}

static void mat6_vec(const double A[36], const double x[6], double y[6]) {
    for (int i = 0; i < 6; i++) {
        double s = 0.0;
        for (int j = 0; j < 6; j++) s += A[6 * i + j] * x[j];
        y[i] = s;
    }
}

INLINE void rotate_rot(int k, int i, int j, const double R[9], const double *M, double out[9]) {
    double T[9];
    for (int b = 0; b < 3; b++) {    /* T = R M */
        T[3 * k + b] = M[6 * k + b];
        T[3 * i + b] = R[3 * i + i] * M[6 * i + b] + R[3 * i + j] * M[6 * j + b];
        T[3 * j + b] = R[3 * j + i] * M[6 * i + b] + R[3 * j + j] * M[6 * j + b];
    }
    for (int a = 0; a < 3; a++) {    /* out = T R^T */
        const double *Ta = T + 3 * a;
        out[3 * a + k] = Ta[k];
        out[3 * a + i] = Ta[i] * R[3 * i + i] + Ta[j] * R[3 * i + j];
        out[3 * a + j] = Ta[i] * R[3 * j + i] + Ta[j] * R[3 * j + j];
    }
}

/* R M R^T for a 3x3 block M of a 6x6 matrix (row stride 6) into out (3x3);
 * k >= 0: R is a rotation about e_k (see mat3_vec_k) */
static void rotate_block(const double R[9], int k, const double *M, double out[9]) {
    double T[9];
    if (k >= 0) {
        BY_AXIS(k, rotate_rot, R, M, out)
        return;
    }
    for (int i = 0; i < 3; i++)          /* T = R M */
        for (int j = 0; j < 3; j++)
            T[3 * i + j] = R[3 * i] * M[j] + R[3 * i + 1] * M[6 + j] + R[3 * i + 2] * M[12 + j];
    for (int i = 0; i < 3; i++)          /* out = T R^T */
        for (int j = 0; j < 3; j++)
            out[3 * i + j] = T[3 * i] * R[3 * j] + T[3 * i + 1] * R[3 * j + 1] + T[3 * i + 2] * R[3 * j + 2];
}

/* IAp = Ip + Y^T Ia Y: the parent's inertia Ip plus an articulated inertia moved to its frame, with
 * Y = X^{-1} = [[R^T, -R^T P], [0, R^T]] (parent -> child motion), P = [p]x.
 * With A', B', C' the blocks of Ia rotated by R (M' = R M R^T), W = P A',
 * Q = P B', Z = P W^T, the product is
 *     [[A',        B' + W^T          ],
 *      [B'^T + W,  C' + Q + Q^T + Z^T]]
 * (Featherstone 2008, eq. 2.66, written for the (linear, angular) order). */
static void inertia_to_parent(const SE3 *X, int k, const double Ia[36], const double Ip[36], double IAp[36]) {
    double A[9], B[9], C[9], W[9], Q[9], Z[9];
    rotate_block(X->R, k, Ia, A);
    rotate_block(X->R, k, Ia + 3, B);
    rotate_block(X->R, k, Ia + 21, C);
    for (int j = 0; j < 3; j++) {        /* columns: W = p x A'_j, Q = p x B'_j */
        double a[3] = {A[j], A[3 + j], A[6 + j]}, b[3] = {B[j], B[3 + j], B[6 + j]}, wa[3], qb[3];
        cross(X->p, a, wa);
        cross(X->p, b, qb);
        for (int i = 0; i < 3; i++) { W[3 * i + j] = wa[i]; Q[3 * i + j] = qb[i]; }
    }
    for (int j = 0; j < 3; j++) {        /* Z's column j = p x (row j of W) */
        double z[3];
        cross(X->p, W + 3 * j, z);
        for (int i = 0; i < 3; i++) Z[3 * i + j] = z[i];
    }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            IAp[6 * i + j] = Ip[6 * i + j] + A[3 * i + j];
            IAp[6 * i + j + 3] = Ip[6 * i + j + 3] + (B[3 * i + j] + W[3 * j + i]);
            IAp[6 * (i + 3) + j] = Ip[6 * (i + 3) + j] + (B[3 * j + i] + W[3 * i + j]);
            IAp[6 * (i + 3) + j + 3] = Ip[6 * (i + 3) + j + 3] + (C[3 * i + j] + Q[3 * i + j] + Q[3 * j + i] + Z[3 * j + i]);
        }
}

/* spatial inertia (6x6, motion (v, w) -> force (f, n)) of a body of mass m,
 * centre of mass c and rotational inertia Ic about c, added into I */
static void add_inertia(double I[36], double m, const double c[3], const double Ic[9]) {
    double cx[9] = {0, -c[2], c[1], c[2], 0, -c[0], -c[1], c[0], 0};
    for (int i = 0; i < 3; i++) {
        I[6 * i + i] += m;
        for (int j = 0; j < 3; j++) {
            double cxcx = 0.0;
            for (int k = 0; k < 3; k++) cxcx += cx[3 * i + k] * cx[3 * k + j];
            I[6 * i + j + 3] -= m * cx[3 * i + j];
            I[6 * (i + 3) + j] += m * cx[3 * i + j];
            I[6 * (i + 3) + j + 3] += Ic[3 * i + j] - m * cxcx;
        }
    }
}

/* ------------------------------------------------------------------ noise */

static uint64_t splitmix64(uint64_t *s) {  /* S. Vigna's splitmix64 */
    uint64_t z = (*s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

static double uniform01(uint64_t *s) {  /* in (0, 1]: 53 random bits */
    return ((double)(splitmix64(s) >> 11) + 1.0) * (1.0 / 9007199254740992.0);
}

static void draw_noise(Robot *r) {  /* Box-Muller, two normals per pair of uniforms */
    for (int k = 0; k < 12; k += 2) {
        double rad = sqrt(-2.0 * log(uniform01(&r->rng))), th = 6.283185307179586 * uniform01(&r->rng);
        r->noise[k] = rad * cos(th);
        r->noise[k + 1] = rad * sin(th);
    }
}

/* ------------------------------------------------------------------ dynamics */

/* Spatial inertias from the model and the (tunable) payload; recomputed only
 * when m_payload or c_payload changed since the last call. */
static void update_inertias(ModelInstance *m, Robot *r) {
    const double *payload = &m->r[VR_m_payload];
    double now[4] = {payload[0], m->r[VR_c_payload_1], m->r[VR_c_payload_1 + 1], m->r[VR_c_payload_1 + 2]};
    if (r->inertias_valid && memcmp(now, r->payload, sizeof now) == 0) return;
    memcpy(r->payload, now, sizeof now);
    r->inertias_valid = 1;
    r->motion_at_state = 0;
    for (int i = 0; i < NJ; i++) {
        memset(r->I[i], 0, sizeof r->I[i]);
        add_inertia(r->I[i], r->mass[i], r->com[i], r->Ic[i]);
    }
    double cp[3], zero[9] = {0};
    mat3_vec(r->tool.R, &m->r[VR_c_payload_1], cp);
    for (int i = 0; i < 3; i++) cp[i] += r->tool.p[i];
    memset(r->Ip, 0, sizeof r->Ip);
    add_inertia(r->Ip, m->r[VR_m_payload], cp, zero);
    for (int k = 0; k < 36; k++) r->I[NJ - 1][k] += r->Ip[k];
}

/* Effective joint forces: input limited to +-tau_max, minus viscous and
 * smoothed Coulomb friction f_c tanh(qd / v_coulomb) (a sign function if
 * v_coulomb <= 0). */
static void joint_forces(const ModelInstance *m, Robot *r, const double *qd) {
    for (int i = 0; i < NJ; i++) {
        double vc = m->r[VR_v_coulomb_1 + i];
        double lim = fabs(m->r[VR_tau_max_1 + i]), t = m->r[VR_tau_1 + i];
        t = t > lim ? lim : (t < -lim ? -lim : t);
        double fc = m->r[VR_f_coulomb_1 + i];
        if (fc != 0.0) t -= fc * (vc > 0.0 ? tanh(qd[i] / vc) : (qd[i] > 0.0) - (qd[i] < 0.0));
        r->tau[i] = t - m->r[VR_b_visc_1 + i] * qd[i];
    }
}

/* Joint transforms at q, and forward kinematics (oM) if with_oM. */
static void kinematics(Robot *r, const double *q, int with_oM) {
    for (int i = 0; i < NJ; i++) {
        const double *a = r->axis[i];
        SE3 J;
        if (r->prismatic[i]) {
            memcpy(J.R, (double[9]){1, 0, 0, 0, 1, 0, 0, 0, 1}, sizeof J.R);
            for (int k = 0; k < 3; k++) J.p[k] = a[k] * q[i];
        } else {  /* Rodrigues: R = I + sin q [a]x + (1 - cos q) [a]x^2 */
            double s = sin(q[i]), cm = 1.0 - cos(q[i]);
            double ax[9] = {0, -a[2], a[1], a[2], 0, -a[0], -a[1], a[0], 0};
            for (int u = 0; u < 3; u++)
                for (int w = 0; w < 3; w++) {
                    double ax2 = a[u] * a[w] - (u == w);
                    J.R[3 * u + w] = (u == w) + s * ax[3 * u + w] + cm * ax2;
                }
            J.p[0] = J.p[1] = J.p[2] = 0.0;
        }
        if (r->xk[i] >= 0) {  /* place.R = I and J.R about e_k: X = (J.R, place.p + J.p), J.p zero but along a prismatic axis */
            int k = r->xk[i];
            memcpy(r->X[i].R, J.R, sizeof J.R);
            memcpy(r->X[i].p, r->place[i].p, sizeof J.p);
            if (r->prismatic[i]) r->X[i].p[k] = J.p[k] + r->place[i].p[k];
        } else if (r->ak[i] >= 0) se3_mul_k(&r->place[i], &J, r->ak[i], &r->X[i]);  /* J.R is a rotation about e_k */
        else se3_mul(&r->place[i], &J, &r->X[i]);
        if (!with_oM) continue;
        if (i == 0) r->oM[0] = r->X[0];
        else if (r->xk[i] >= 0) se3_mul_k(&r->oM[i - 1], &r->X[i], r->xk[i], &r->oM[i]);
        else se3_mul(&r->oM[i - 1], &r->X[i], &r->oM[i]);
    }
}

/* External wrench: F_ext (base frame, about the end-effector point) in the
 * last joint frame, about its origin. Needs kinematics(). */
static void external_wrench(const ModelInstance *m, Robot *r) {
    const SE3 *oM = &r->oM[NJ - 1];
    const double *F = &m->r[VR_F_ext_1];
    double pe[3], fo[6];
    mat3_vec(oM->R, r->tool.p, pe);
    for (int k = 0; k < 3; k++) pe[k] += oM->p[k];
    cross(pe, F, fo + 3);
    for (int k = 0; k < 3; k++) { fo[k] = F[k]; fo[3 + k] += F[3 + k]; }
    force_inv(oM, fo, r->fext);
}

/* The motion subspace S_i: axis[i] in the linear (prismatic) or angular
 * (revolute) half. An axis exactly +e_k (r->ak) gives its one component
 * without the products with the axis's zeros and one (as mat3_vec_k). */
static void S_times(const Robot *r, int i, double s, double out[6]) {  /* out = S_i s */
    int off = r->prismatic[i] ? 0 : 3;
    memset(out, 0, 6 * sizeof(double));
    if (r->ak[i] >= 0) out[off + r->ak[i]] = s;
    else
        for (int k = 0; k < 3; k++) out[off + k] = r->axis[i][k] * s;
}

static double S_dot(const Robot *r, int i, const double x[6]) {  /* S_i^T x */
    const double *y = x + (r->prismatic[i] ? 0 : 3);
    if (r->ak[i] >= 0) return y[r->ak[i]];
    return r->axis[i][0] * y[0] + r->axis[i][1] * y[1] + r->axis[i][2] * y[2];
}

/* F_ext is exactly zero: the external wrench and forward kinematics are not needed. */
static int no_external_force(const ModelInstance *m) {
    const double *F = &m->r[VR_F_ext_1];
    for (int k = 0; k < 6; k++)
        if (F[k] != 0.0) return 0;
    return 1;
}

/* ABA (Featherstone's Table 7.1), in two parts: aba_motion the passes that
 * depend only on (q, qd) and the inertias, aba_forces those that depend on
 * the joint forces r->tau and F_ext. Each value is computed by the same
 * operations as in one interleaved pass; model_step's first evaluation of a
 * step, at the state model_outputs has just evaluated, runs aba_forces only. */

/* Joint transforms (and poses r->oM with with_oM), link velocities r->v, bias
 * accelerations r->c and forces r->b, articulated inertias and their U_i, D_i
 * and articulated bias terms r->t = Ia_i c_i. */
static void aba_motion(Robot *r, const double *q, const double *qd, int with_oM) {
    r->motion_at_state = 0;
    kinematics(r, q, with_oM);
    for (int i = 0; i < NJ; i++) {  /* pass 1: velocities, bias terms */
        double vJ[6], h[6];
        S_times(r, i, qd[i], vJ);
        if (i == 0) memcpy(r->v[0], vJ, sizeof vJ);
        else {
            motion_inv(&r->X[i], r->xk[i], r->v[i - 1], r->v[i]);
            for (int k = 0; k < 6; k++) r->v[i][k] += vJ[k];
        }
        if (r->ak[i] >= 0) cross_m_axis(r->v[i], r->prismatic[i], r->ak[i], qd[i], r->c[i]);
        else cross_m(r->v[i], vJ, r->c[i]);
        body_inertia_vec(r->I[i], r->v[i], h);
        cross_f(r->v[i], h, r->b[i]);
    }
    for (int i = NJ - 1; i >= 0; i--) {  /* pass 2, inertias: the last link's is its own, the others' set by their child */
        const double *IA = i == NJ - 1 ? r->I[i] : r->IA[i];
        double *U = r->U[i];
        int off = r->prismatic[i] ? 0 : 3, ak = r->ak[i];
        if (ak >= 0)  /* IA S_i: the column of the axis (see S_times) */
            for (int row = 0; row < 6; row++) U[row] = IA[6 * row + off + ak];
        else
            for (int row = 0; row < 6; row++)
                U[row] = IA[6 * row + off] * r->axis[i][0] + IA[6 * row + off + 1] * r->axis[i][1]
                       + IA[6 * row + off + 2] * r->axis[i][2];
        r->D[i] = S_dot(r, i, U);
        if (i > 0) {
            double Ia[36];
            double invD = r->invD[i] = 1.0 / r->D[i];
            for (int row = 0; row < 6; row++)
                for (int col = 0; col < 6; col++) Ia[6 * row + col] = IA[6 * row + col] - U[row] * U[col] * invD;
            mat6_vec(Ia, r->c[i], r->t[i]);
            inertia_to_parent(&r->X[i], r->xk[i], Ia, r->I[i - 1], r->IA[i - 1]);
        }
    }
}

/* Joint accelerations r->qdd and link accelerations r->a (including the
 * fictitious -g) under r->tau, F_ext and gravity g, after aba_motion (with
 * poses when F_ext is not zero). With F_ext exactly zero (no_fext), r->fext
 * is zero (force_inv's products with it give zeros: only a zero's sign
 * differs). */
static void aba_forces(const ModelInstance *m, Robot *r, int no_fext) {
    if (no_fext) memset(r->fext, 0, sizeof r->fext);
    else external_wrench(m, r);
    memcpy(r->pA, r->b, sizeof r->pA);
    for (int k = 0; k < 6; k++) r->pA[NJ - 1][k] -= r->fext[k];
    for (int i = NJ - 1; i >= 0; i--) {  /* pass 2, bias forces */
        const double *U = r->U[i];
        r->u[i] = r->tau[i] - S_dot(r, i, r->pA[i]);
        if (i > 0) {
            double pa[6], pp[6], invD = r->invD[i];
            for (int k = 0; k < 6; k++) pa[k] = r->pA[i][k] + r->t[i][k] + U[k] * r->u[i] * invD;
            force_act(&r->X[i], r->xk[i], pa, pp);
            for (int k = 0; k < 6; k++) r->pA[i - 1][k] += pp[k];
        }
    }
    double a0[6] = {-m->r[VR_g_1], -m->r[VR_g_1 + 1], -m->r[VR_g_1 + 2], 0, 0, 0};
    for (int i = 0; i < NJ; i++) {  /* pass 3: accelerations */
        double ap[6];
        motion_inv(&r->X[i], r->xk[i], i == 0 ? a0 : r->a[i - 1], ap);
        for (int k = 0; k < 6; k++) ap[k] += r->c[i][k];
        r->qdd[i] = (r->u[i] - (r->U[i][0] * ap[0] + r->U[i][1] * ap[1] + r->U[i][2] * ap[2]
                               + r->U[i][3] * ap[3] + r->U[i][4] * ap[4] + r->U[i][5] * ap[5])) / r->D[i];
        double sq[6];
        S_times(r, i, r->qdd[i], sq);
        for (int k = 0; k < 6; k++) r->a[i][k] = ap[k] + sq[k];
    }
}

/* ABA at (q, qd): r->qdd, r->v, r->a, and the poses r->oM with with_oM. */
static void aba(const ModelInstance *m, Robot *r, const double *q, const double *qd, int with_oM) {
    int no_fext = no_external_force(m);
    aba_motion(r, q, qd, with_oM || !no_fext);
    aba_forces(m, r, no_fext);
}

/* Joint accelerations of the state derivative (one ABA evaluation). */
static void derivative(ModelInstance *m, Robot *r, const double *q, const double *qd, double *qdd) {
    joint_forces(m, r, qd);
    aba(m, r, q, qd, 0);
    memcpy(qdd, r->qdd, sizeof r->qdd);
}

/* ------------------------------------------------------------------ model file */

static int read_doubles(FILE *fp, double *x, int n) {
    for (int k = 0; k < n; k++)
        if (fscanf(fp, "%lf", &x[k]) != 1) return 1;
    return 0;
}

static int load_model(ModelInstance *m, Robot *r) {
    char path[4200], word[64], kind[8];
    int version = 0, n = 0;
    snprintf(path, sizeof path, "%s/model.txt", m->resource_dir);
    FILE *fp = fopen(path, "r");
    if (!fp) {
        model_log(m, fmi2Error, "cannot open %s", path);
        return 1;
    }
    int bad = fscanf(fp, "%63s %d", word, &version) != 2 || strcmp(word, "cosim-robot-model") != 0
              || version != MODEL_TEXT_VERSION;
    if (!bad) bad = fscanf(fp, "%63s %*s %63s %d", word, word, &n) != 3 || strcmp(word, "joints") != 0;
    if (!bad && n != NJ) {
        model_log(m, fmi2Error, "%s has %d joints but the model description %d: rebuild the FMU", path, n, NJ);
        fclose(fp);
        return 1;
    }
    for (int i = 0; !bad && i < NJ; i++) {
        double in[6];
        bad = fscanf(fp, "%63s %7s", word, kind) != 2 || strcmp(word, "joint") != 0
              || read_doubles(fp, r->axis[i], 3) || read_doubles(fp, r->place[i].R, 9)
              || read_doubles(fp, r->place[i].p, 3) || read_doubles(fp, &r->mass[i], 1)
              || read_doubles(fp, r->com[i], 3) || read_doubles(fp, in, 6);
        r->prismatic[i] = kind[0] == 'P';
        double Ic[9] = {in[0], in[1], in[2], in[1], in[3], in[4], in[2], in[4], in[5]};
        memcpy(r->Ic[i], Ic, sizeof Ic);
    }
    if (!bad) bad = fscanf(fp, "%63s", word) != 1 || strcmp(word, "tool") != 0
                    || read_doubles(fp, r->tool.R, 9) || read_doubles(fp, r->tool.p, 3);
    fclose(fp);
    if (bad) {
        model_log(m, fmi2Error, "%s is not a cosim robot model (format %d): rebuild the FMU", path,
                  MODEL_TEXT_VERSION);
        return 1;
    }
    return 0;
}

/* ------------------------------------------------------------------ FMI model interface */

int model_init(ModelInstance *m) {
    if (m->i[VR_substeps] < 1) {
        model_log(m, fmi2Error, "substeps must be at least 1, got %d", m->i[VR_substeps]);
        return 1;
    }
    Robot *r = (Robot *)calloc(1, sizeof(Robot));
    if (!r) {
        model_log(m, fmi2Error, "out of memory");
        return 1;
    }
    m->state = r;
    if (load_model(m, r) != 0) return 1;
    static const double identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    for (int i = 0; i < NJ; i++) {
        const double *a = r->axis[i];
        r->ak[i] = -1;
        for (int k = 0; k < 3; k++)
            if (a[k] == 1.0 && a[(k + 1) % 3] == 0.0 && a[(k + 2) % 3] == 0.0) r->ak[i] = k;
        r->xk[i] = memcmp(r->place[i].R, identity, sizeof identity) == 0 ? r->ak[i] : -1;
    }
    for (int i = 0; i < NJ; i++) {
        r->q[i] = m->r[VR_q0_1 + i];
        r->qd[i] = m->r[VR_qd0_1 + i];
    }
    r->rng = (uint64_t)(int64_t)m->i[VR_seed];
    draw_noise(r);
    return 0;
}

void model_outputs(ModelInstance *m) {
    Robot *r = (Robot *)m->state;
    if (!r) return;
    update_inertias(m, r);
    joint_forces(m, r, r->qd);
    aba(m, r, r->q, r->qd, 1);
    r->motion_at_state = 1;
    for (int i = 0; i < NJ; i++) {
        m->r[VR_q_1 + i] = r->q[i];
        m->r[VR_qd_1 + i] = r->qd[i];
        m->r[VR_qdd_1 + i] = r->qdd[i];
    }
    /* RNEA backward pass with the ABA accelerations: f_i = I a + v x* I v - f_ext (v x* I v: ABA's r->b) */
    for (int i = 0; i < NJ; i++) {
        body_inertia_vec(r->I[i], r->a[i], r->f[i]);
        for (int k = 0; k < 6; k++) r->f[i][k] += r->b[i][k];
    }
    for (int k = 0; k < 6; k++) r->f[NJ - 1][k] -= r->fext[k];
    for (int i = NJ - 1; i > 0; i--) {
        double fp[6];
        force_act(&r->X[i], r->xk[i], r->f[i], fp);
        for (int k = 0; k < 6; k++) r->f[i - 1][k] += fp[k];
    }
    double sf = m->r[VR_noise_force], st = m->r[VR_noise_torque];
    double fb[6];
    force_act(&r->X[0], r->xk[0], r->f[0], fb);
    for (int k = 0; k < 6; k++)
        m->r[VR_F_base_1 + k] = -fb[k] + (k < 3 ? sf : st) * r->noise[6 + k];
    /* wrist: the tool side's wrench on the last link = f_ext - (I_p a + v x* I_p v) */
    const int n = NJ - 1;
    double fl[6], h[6], b[6], ft[6];
    mat6_vec(r->Ip, r->a[n], fl);
    mat6_vec(r->Ip, r->v[n], h);
    cross_f(r->v[n], h, b);
    for (int k = 0; k < 6; k++) fl[k] = r->fext[k] - fl[k] - b[k];
    force_inv(&r->tool, fl, ft);
    for (int k = 0; k < 6; k++) m->r[VR_F_wrist_1 + k] = ft[k] + (k < 3 ? sf : st) * r->noise[k];
    /* end-effector pose and twist in the base frame */
    SE3 oT;
    se3_mul(&r->oM[n], &r->tool, &oT);
    for (int k = 0; k < 3; k++) m->r[VR_p_1 + k] = oT.p[k];
    for (int k = 0; k < 9; k++) m->r[VR_R_1 + k] = oT.R[k];
    double vt[3], wt[3];
    cross(r->v[n] + 3, r->tool.p, vt);
    for (int k = 0; k < 3; k++) vt[k] += r->v[n][k];
    mat3_vec(r->oM[n].R, vt, &m->r[VR_v_1]);
    mat3_vec(r->oM[n].R, r->v[n] + 3, wt);
    memcpy(&m->r[VR_w_1], wt, sizeof wt);
}

int model_step(ModelInstance *m, double h) {
    Robot *r = (Robot *)m->state;
    int ns = model_substeps(m, h, 0.0, m->i[VR_substeps]);
    if (!ns) return 1;
    double dt = h / ns;
    double q1[NJ], v1[NJ], k1q[NJ], k1v[NJ], k2q[NJ], k2v[NJ], k3q[NJ], k3v[NJ], k4v[NJ];
    update_inertias(m, r);
    for (int s = 0; s < ns; s++) {
        double *q = r->q, *qd = r->qd;
        memcpy(k1q, qd, sizeof k1q);
        if (s == 0 && r->motion_at_state) {  /* model_outputs evaluated this state: only the forces changed */
            joint_forces(m, r, qd);
            aba_forces(m, r, no_external_force(m));
            memcpy(k1v, r->qdd, sizeof r->qdd);
        } else
            derivative(m, r, q, qd, k1v);
        for (int i = 0; i < NJ; i++) { q1[i] = q[i] + 0.5 * dt * k1q[i]; v1[i] = qd[i] + 0.5 * dt * k1v[i]; }
        memcpy(k2q, v1, sizeof k2q);
        derivative(m, r, q1, v1, k2v);
        for (int i = 0; i < NJ; i++) { q1[i] = q[i] + 0.5 * dt * k2q[i]; v1[i] = qd[i] + 0.5 * dt * k2v[i]; }
        memcpy(k3q, v1, sizeof k3q);
        derivative(m, r, q1, v1, k3v);
        for (int i = 0; i < NJ; i++) { q1[i] = q[i] + dt * k3q[i]; v1[i] = qd[i] + dt * k3v[i]; }
        derivative(m, r, q1, v1, k4v);
        for (int i = 0; i < NJ; i++) {
            q[i] += dt / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + v1[i]);
            qd[i] += dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
        }
    }
    for (int i = 0; i < NJ; i++) {
        if (!isfinite(r->q[i]) || !isfinite(r->qd[i])) {
            model_log(m, fmi2Error, "joint %d diverged (q = %g, qd = %g) at t = %g s: reduce the step or raise substeps",
                      i + 1, r->q[i], r->qd[i], m->time);
            return 1;
        }
    }
    draw_noise(r);
    return 0;
}

void model_free(ModelInstance *m) {
    free(m->state);
    m->state = NULL;
}
