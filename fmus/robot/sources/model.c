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

/* Spatial inertias in structured form (R. Featherstone, Rigid Body Dynamics
 * Algorithms, 2008, sec. 2.13 and 7.3; pinocchio's Inertia does the same): a
 * symmetric 6x6 inertia [[M, H], [H^T, J]] (motion (v, w) -> force (f, n):
 * f = M v + H w, n = H^T v + J w) is kept as its symmetric blocks M and J
 * (6 entries each, SYM order xx, xy, xz, yy, yz, zz) and the full block H.
 * A rigid body's is m 1, H = -[h]x (h = m c), J = Ic - m [c]x^2 (Body). */
typedef struct { double M[6], H[9], J[6]; } Inertia;
typedef struct { double m, h[3], J[6]; } Body;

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
    Body I[NJ];                /* spatial inertia in the joint frame, payload included on the last link */
    Inertia Ib[NJ];            /* the same in the articulated inertias' form */
    double Ip[36];             /* payload's spatial inertia in the last joint frame */
    double payload[4];         /* m_payload, c_payload that I and Ip were computed from */
    int inertias_valid;
    double tau[NJ];            /* effective joint force: limited input minus friction */
    SE3 X[NJ], oM[NJ];         /* joint frame in parent frame; in base frame */
    double v[NJ][6], c[NJ][6], a[NJ][6], pA[NJ][6], U[NJ][6], D[NJ], u[NJ];
    Inertia IA[NJ];            /* articulated inertias */
    double b[NJ][6], t[NJ][6], invD[NJ];  /* bias forces v x* I v; Ia c; 1 / D */
    int motion_at_state;       /* the (q, qd) passes above hold for (r->q, r->qd), poses included */
    double fext[6];            /* external wrench in the last joint frame */
    double f[NJ][6];           /* force transmitted through joint i, joint i frame */
    double qdd[NJ];
} Robot;

/* ------------------------------------------------------------------ 3-vectors, SE3 */

#define INLINE static inline __attribute__((always_inline))

INLINE void cross(const double a[3], const double b[3], double out[3]) {
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    out[0] = x; out[1] = y; out[2] = z;
}

INLINE void mat3_vec(const double R[9], const double x[3], double y[3]) {
    double a = R[0] * x[0] + R[1] * x[1] + R[2] * x[2];
    double b = R[3] * x[0] + R[4] * x[1] + R[5] * x[2];
    double c = R[6] * x[0] + R[7] * x[1] + R[8] * x[2];
    y[0] = a; y[1] = b; y[2] = c;
}

INLINE void mat3T_vec(const double R[9], const double x[3], double y[3]) {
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
 * built-in models but the PUMA's) has X.R = R_k(q): row and column k those of
 * the identity. The functions below take K = k, or K = -1 for a full
 * rotation; each is written once and inlined with K a constant (BY_K), so
 * that for K >= 0 the compiler drops the structural zeros and ones and turns
 * the index arithmetic into fixed offsets. AX_I, AX_J: the two other axes. */
#define AX_I(K) ((K) == 0 ? 1 : 0)
#define AX_J(K) ((K) == 2 ? 1 : 2)
#define BY_K(k, f, ...)                         \
    switch (k) {                                \
    case 0: f(0, __VA_ARGS__); break;           \
    case 1: f(1, __VA_ARGS__); break;           \
    case 2: f(2, __VA_ARGS__); break;           \
    default: f(-1, __VA_ARGS__); break;         \
    }

INLINE void rot_vec(int K, const double R[9], const double x[3], double y[3]) {  /* y = R x */
    if (K < 0) { mat3_vec(R, x, y); return; }
    const int i = AX_I(K), j = AX_J(K);
    double a = R[3 * i + i] * x[i] + R[3 * i + j] * x[j];
    double b = R[3 * j + i] * x[i] + R[3 * j + j] * x[j];
    y[K] = x[K]; y[i] = a; y[j] = b;
}

INLINE void rotT_vec(int K, const double R[9], const double x[3], double y[3]) {  /* y = R^T x */
    if (K < 0) { mat3T_vec(R, x, y); return; }
    const int i = AX_I(K), j = AX_J(K);
    double a = R[3 * i + i] * x[i] + R[3 * j + i] * x[j];
    double b = R[3 * i + j] * x[i] + R[3 * j + j] * x[j];
    y[K] = x[K]; y[i] = a; y[j] = b;
}

/* out = A * B with B.R a rotation about e_K */
INLINE void se3_mul_K(int K, const SE3 *A, const SE3 *B, SE3 *out) {
    if (K < 0) { se3_mul(A, B, out); return; }
    const int i = AX_I(K), j = AX_J(K);
    SE3 r;
    for (int a = 0; a < 3; a++) {
        const double *Aa = A->R + 3 * a;
        r.R[3 * a + K] = Aa[K];
        r.R[3 * a + i] = Aa[i] * B->R[3 * i + i] + Aa[j] * B->R[3 * j + i];
        r.R[3 * a + j] = Aa[i] * B->R[3 * i + j] + Aa[j] * B->R[3 * j + j];
    }
    mat3_vec(A->R, B->p, r.p);
    for (int a = 0; a < 3; a++) r.p[a] += A->p[a];
    *out = r;
}

/* motion from parent to child coordinates: m_child = X^-1 m_parent (X.R about e_K) */
INLINE void motion_inv_K(int K, const SE3 *X, const double mp[6], double mc[6]) {
    double t[3];
    cross(X->p, mp + 3, t);
    for (int i = 0; i < 3; i++) t[i] = mp[i] - t[i];
    rotT_vec(K, X->R, t, mc);
    rotT_vec(K, X->R, mp + 3, mc + 3);
}

/* force from child to parent coordinates: f_parent = X^* f_child (X.R about e_K) */
INLINE void force_act_K(int K, const SE3 *X, const double fc[6], double fp[6]) {
    double t[3];
    rot_vec(K, X->R, fc, fp);
    rot_vec(K, X->R, fc + 3, fp + 3);
    cross(X->p, fp, t);
    for (int i = 0; i < 3; i++) fp[3 + i] += t[i];
}

static void force_act(const SE3 *X, int k, const double fc[6], double fp[6]) { BY_K(k, force_act_K, X, fc, fp) }

/* force from parent to child coordinates */
static void force_inv(const SE3 *X, const double fp[6], double fc[6]) {
    double t[3];
    cross(X->p, fp, t);
    for (int i = 0; i < 3; i++) t[i] = fp[3 + i] - t[i];
    mat3T_vec(X->R, fp, fc);
    mat3T_vec(X->R, t, fc + 3);
}

/* spatial cross products: motion x motion and motion x* force */
INLINE void cross_m(const double v[6], const double m[6], double out[6]) {
    double a[3], b[3];
    cross(v + 3, m, a);
    cross(v, m + 3, b);
    for (int i = 0; i < 3; i++) out[i] = a[i] + b[i];
    cross(v + 3, m + 3, out + 3);
}

INLINE void cross_f(const double v[6], const double f[6], double out[6]) {
    double a[3], b[3];
    cross(v + 3, f, out);
    cross(v + 3, f + 3, a);
    cross(v, f, b);
    for (int i = 0; i < 3; i++) out[3 + i] = a[i] + b[i];
}

/* out = x times (w e_k), cross() with the zero components of w e_k dropped */
INLINE void cross_axis(const double x[3], int k, double w, double out[3]) {
    switch (k) {
    case 0: out[0] = 0.0; out[1] = x[2] * w; out[2] = -(x[1] * w); break;
    case 1: out[0] = -(x[2] * w); out[1] = 0.0; out[2] = x[0] * w; break;
    default: out[0] = x[1] * w; out[1] = -(x[0] * w); out[2] = 0.0; break;
    }
}

/* cross_m(v, S_i w) for joint i's axis exactly +e_k (r->ak): the terms with
 * the joint motion's five zeros dropped */
INLINE void cross_m_axis(const double v[6], int prismatic, int k, double w, double out[6]) {
    if (prismatic) {                     /* S w = (w e_k, 0) */
        cross_axis(v + 3, k, w, out);
        out[3] = out[4] = out[5] = 0.0;
    } else {                             /* S w = (0, w e_k) */
        cross_axis(v, k, w, out);
        cross_axis(v + 3, k, w, out + 3);
    }
}

/* ------------------------------------------------------------------ spatial inertias */

static const int SYM[3][3] = {{0, 1, 2}, {1, 3, 4}, {2, 4, 5}};

/* y = I x for a rigid body: f = m v + w x h, n = h x v + J w */
INLINE void body_vec(const Body *b, const double x[6], double y[6]) {
    const double *v = x, *w = x + 3, *h = b->h, *J = b->J;
    double r[6];
    r[0] = b->m * v[0] + (w[1] * h[2] - w[2] * h[1]);
    r[1] = b->m * v[1] + (w[2] * h[0] - w[0] * h[2]);
    r[2] = b->m * v[2] + (w[0] * h[1] - w[1] * h[0]);
    r[3] = (h[1] * v[2] - h[2] * v[1]) + (J[0] * w[0] + J[1] * w[1] + J[2] * w[2]);
    r[4] = (h[2] * v[0] - h[0] * v[2]) + (J[1] * w[0] + J[3] * w[1] + J[4] * w[2]);
    r[5] = (h[0] * v[1] - h[1] * v[0]) + (J[2] * w[0] + J[4] * w[1] + J[5] * w[2]);
    memcpy(y, r, sizeof r);
}

/* y = I x for an articulated inertia */
INLINE void inertia_vec(const Inertia *I, const double x[6], double y[6]) {
    const double *M = I->M, *H = I->H, *J = I->J, *v = x, *w = x + 3;
    double r[6];
    r[0] = M[0] * v[0] + M[1] * v[1] + M[2] * v[2] + H[0] * w[0] + H[1] * w[1] + H[2] * w[2];
    r[1] = M[1] * v[0] + M[3] * v[1] + M[4] * v[2] + H[3] * w[0] + H[4] * w[1] + H[5] * w[2];
    r[2] = M[2] * v[0] + M[4] * v[1] + M[5] * v[2] + H[6] * w[0] + H[7] * w[1] + H[8] * w[2];
    r[3] = H[0] * v[0] + H[3] * v[1] + H[6] * v[2] + J[0] * w[0] + J[1] * w[1] + J[2] * w[2];
    r[4] = H[1] * v[0] + H[4] * v[1] + H[7] * v[2] + J[1] * w[0] + J[3] * w[1] + J[4] * w[2];
    r[5] = H[2] * v[0] + H[5] * v[1] + H[8] * v[2] + J[2] * w[0] + J[4] * w[1] + J[5] * w[2];
    memcpy(y, r, sizeof r);
}

static void body_to_inertia(const Body *b, Inertia *I) {
    const double *h = b->h;
    double M[6] = {b->m, 0, 0, b->m, 0, b->m}, H[9] = {0, h[2], -h[1], -h[2], 0, h[0], h[1], -h[0], 0};  /* -[h]x */
    memcpy(I->M, M, sizeof M);
    memcpy(I->H, H, sizeof H);
    memcpy(I->J, b->J, sizeof I->J);
}

/* out = R S R^T for a symmetric S (SYM order), R about e_K */
INLINE void rotate_sym_K(int K, const double R[9], const double S[6], double out[6]) {
    double r[6];
    if (K >= 0) {  /* G = R's (i, j) block: out = [[S_kk, (G s_k)^T], [G s_k, G S_b G^T]] */
        const int i = AX_I(K), j = AX_J(K);
        double a = R[3 * i + i], b = R[3 * i + j], c = R[3 * j + i], d = R[3 * j + j];
        double Sii = S[SYM[i][i]], Sij = S[SYM[i][j]], Sjj = S[SYM[j][j]], Ski = S[SYM[K][i]], Skj = S[SYM[K][j]];
        double t0 = a * Sii + b * Sij, t1 = a * Sij + b * Sjj;   /* row i of G S_b */
        double t2 = c * Sii + d * Sij, t3 = c * Sij + d * Sjj;   /* row j of G S_b */
        r[SYM[K][K]] = S[SYM[K][K]];
        r[SYM[K][i]] = a * Ski + b * Skj;
        r[SYM[K][j]] = c * Ski + d * Skj;
        r[SYM[i][i]] = t0 * a + t1 * b;
        r[SYM[i][j]] = t0 * c + t1 * d;
        r[SYM[j][j]] = t2 * c + t3 * d;
    } else {
        double T[9];
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++)
                T[3 * a + b] = R[3 * a] * S[SYM[0][b]] + R[3 * a + 1] * S[SYM[1][b]] + R[3 * a + 2] * S[SYM[2][b]];
        for (int a = 0; a < 3; a++)
            for (int b = a; b < 3; b++)
                r[SYM[a][b]] = T[3 * a] * R[3 * b] + T[3 * a + 1] * R[3 * b + 1] + T[3 * a + 2] * R[3 * b + 2];
    }
    memcpy(out, r, sizeof r);
}

/* out = R A R^T for a full 3x3 A, R about e_K */
INLINE void rotate_full_K(int K, const double R[9], const double A[9], double out[9]) {
    double T[9];
    if (K >= 0) {
        const int i = AX_I(K), j = AX_J(K);
        double a = R[3 * i + i], b = R[3 * i + j], c = R[3 * j + i], d = R[3 * j + j];
        for (int col = 0; col < 3; col++) {  /* T = R A */
            T[3 * K + col] = A[3 * K + col];
            T[3 * i + col] = a * A[3 * i + col] + b * A[3 * j + col];
            T[3 * j + col] = c * A[3 * i + col] + d * A[3 * j + col];
        }
        for (int row = 0; row < 3; row++) {  /* out = T R^T */
            const double *t = T + 3 * row;
            out[3 * row + K] = t[K];
            out[3 * row + i] = t[i] * a + t[j] * b;
            out[3 * row + j] = t[i] * c + t[j] * d;
        }
        return;
    }
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++)
            T[3 * a + b] = R[3 * a] * A[b] + R[3 * a + 1] * A[3 + b] + R[3 * a + 2] * A[6 + b];
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++)
            out[3 * a + b] = T[3 * a] * R[3 * b] + T[3 * a + 1] * R[3 * b + 1] + T[3 * a + 2] * R[3 * b + 2];
}

/* (P X)[a][b] = (p x column b of X)_a and (X^T P)[a][b] = (column a of X) . (p x e_b), P = [p]x */
#define P_TIMES(p, X, a, b)                                                    \
    ((a) == 0 ? (p)[1] * (X)[6 + (b)] - (p)[2] * (X)[3 + (b)]                  \
     : (a) == 1 ? (p)[2] * (X)[(b)] - (p)[0] * (X)[6 + (b)]                    \
                : (p)[0] * (X)[3 + (b)] - (p)[1] * (X)[(b)])
#define T_TIMES_P(X, p, a, b)                                                  \
    ((b) == 0 ? (X)[3 + (a)] * (p)[2] - (X)[6 + (a)] * (p)[1]                  \
     : (b) == 1 ? (X)[6 + (a)] * (p)[0] - (X)[(a)] * (p)[2]                    \
                : (X)[(a)] * (p)[1] - (X)[3 + (a)] * (p)[0])

/* Ip += X^* Ia X^{-1}: an articulated inertia moved from the child frame to
 * its parent's (X = (R, p), R about e_K; Featherstone 2008, eq. 2.66, in the
 * (linear, angular) order). With M', H', J' the blocks rotated by R and
 * P = [p]x:
 *     M_p = M',  H_p = H' - M' P,  J_p = J' + P H_p - H'^T P
 * (that is J' + P H' - H'^T P - P M' P, symmetric: only its upper half is formed). */
INLINE void inertia_to_parent_K(int K, const SE3 *X, const Inertia *Ia, Inertia *Ip) {
    double M[6], H[9], J[6], Hp[9];
    const double *p = X->p;
    rotate_sym_K(K, X->R, Ia->M, M);
    rotate_full_K(K, X->R, Ia->H, H);
    rotate_sym_K(K, X->R, Ia->J, J);
    for (int a = 0; a < 3; a++) {  /* row a of M' P = (row a of M') x p */
        double m0 = M[SYM[a][0]], m1 = M[SYM[a][1]], m2 = M[SYM[a][2]];
        Hp[3 * a] = H[3 * a] - (m1 * p[2] - m2 * p[1]);
        Hp[3 * a + 1] = H[3 * a + 1] - (m2 * p[0] - m0 * p[2]);
        Hp[3 * a + 2] = H[3 * a + 2] - (m0 * p[1] - m1 * p[0]);
    }
#define J_ENTRY(a, b) Ip->J[SYM[a][b]] += J[SYM[a][b]] + P_TIMES(p, Hp, a, b) - T_TIMES_P(H, p, a, b)
    J_ENTRY(0, 0); J_ENTRY(0, 1); J_ENTRY(0, 2); J_ENTRY(1, 1); J_ENTRY(1, 2); J_ENTRY(2, 2);
#undef J_ENTRY
    for (int e = 0; e < 6; e++) Ip->M[e] += M[e];
    for (int e = 0; e < 9; e++) Ip->H[e] += Hp[e];
}

static void mat6_vec(const double A[36], const double x[6], double y[6]) {
    for (int i = 0; i < 6; i++) {
        double s = 0.0;
        for (int j = 0; j < 6; j++) s += A[6 * i + j] * x[j];
        y[i] = s;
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
    double cp[3], zero[9] = {0};
    mat3_vec(r->tool.R, &m->r[VR_c_payload_1], cp);
    for (int i = 0; i < 3; i++) cp[i] += r->tool.p[i];
    memset(r->Ip, 0, sizeof r->Ip);
    add_inertia(r->Ip, m->r[VR_m_payload], cp, zero);
    for (int i = 0; i < NJ; i++) {  /* the dense 6x6 in Body form: m, h from -[h]x = I[0:3, 3:6], J */
        double I[36] = {0};
        add_inertia(I, r->mass[i], r->com[i], r->Ic[i]);
        if (i == NJ - 1)
            for (int k = 0; k < 36; k++) I[k] += r->Ip[k];
        Body *b = &r->I[i];
        b->m = I[0];
        b->h[0] = I[11]; b->h[1] = -I[5]; b->h[2] = I[4];
        for (int a = 0; a < 3; a++)
            for (int c = a; c < 3; c++) b->J[SYM[a][c]] = I[6 * (a + 3) + c + 3];
        body_to_inertia(b, &r->Ib[i]);
    }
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

/* Joint i's transform X_i at q (joint frame in its parent's). K = r->xk[i]
 * (place.R = I, axis +e_K: X.R = R_K(q) from one sincos) or -1 (Rodrigues:
 * R = I + sin q [a]x + (1 - cos q) [a]x^2, times the placement). */
INLINE void joint_transform_K(int K, Robot *r, int i, double q) {
    SE3 *X = &r->X[i];
    if (K >= 0) {
        const int a = AX_I(K), b = AX_J(K);
        memcpy(X->p, r->place[i].p, sizeof X->p);
        memset(X->R, 0, sizeof X->R);
        X->R[3 * K + K] = 1.0;
        if (r->prismatic[i]) {
            X->R[3 * a + a] = X->R[3 * b + b] = 1.0;
            X->p[K] += q;
        } else {
            double s = sin(q), c = cos(q), sab = K == 1 ? s : -s;  /* [e_K]x[a][b] = -1, +1, -1 for K = 0, 1, 2 */
            X->R[3 * a + a] = X->R[3 * b + b] = c;
            X->R[3 * a + b] = sab;
            X->R[3 * b + a] = -sab;
        }
        return;
    }
    const double *ax = r->axis[i];
    SE3 J;
    if (r->prismatic[i]) {
        memcpy(J.R, (double[9]){1, 0, 0, 0, 1, 0, 0, 0, 1}, sizeof J.R);
        for (int k = 0; k < 3; k++) J.p[k] = ax[k] * q;
    } else {
        double s = sin(q), cm = 1.0 - cos(q);
        double axx[9] = {0, -ax[2], ax[1], ax[2], 0, -ax[0], -ax[1], ax[0], 0};
        for (int u = 0; u < 3; u++)
            for (int w = 0; w < 3; w++)
                J.R[3 * u + w] = (u == w) + s * axx[3 * u + w] + cm * (ax[u] * ax[w] - (u == w));
        J.p[0] = J.p[1] = J.p[2] = 0.0;
    }
    if (r->ak[i] >= 0) BY_K(r->ak[i], se3_mul_K, &r->place[i], &J, X)  /* J.R is a rotation about e_k */
    else se3_mul(&r->place[i], &J, X);
}

/* Joint transforms at q, and forward kinematics (oM) if with_oM. */
static void kinematics(Robot *r, const double *q, int with_oM) {
    for (int i = 0; i < NJ; i++) {
        BY_K(r->xk[i], joint_transform_K, r, i, q[i])
        if (!with_oM) continue;
        if (i == 0) r->oM[0] = r->X[0];
        else BY_K(r->xk[i], se3_mul_K, &r->oM[i - 1], &r->X[i], &r->oM[i])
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
 * without the products with the axis's zeros and one. */
INLINE void S_times(const Robot *r, int i, double s, double out[6]) {  /* out = S_i s */
    int off = r->prismatic[i] ? 0 : 3;
    memset(out, 0, 6 * sizeof(double));
    if (r->ak[i] >= 0) out[off + r->ak[i]] = s;
    else
        for (int k = 0; k < 3; k++) out[off + k] = r->axis[i][k] * s;
}

INLINE double S_dot(const Robot *r, int i, const double x[6]) {  /* S_i^T x */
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
 * the joint forces r->tau and F_ext; model_step's first evaluation of a
 * step, at the state model_outputs has just evaluated, runs aba_forces only.
 * Each pass's body is written once for a joint (the *_K functions) and
 * inlined for K = r->xk[i] a constant (BY_K). */

/* pass 1 at joint i: velocity v_i, bias acceleration c_i = v_i x S_i qd_i, bias force b_i = v_i x* I_i v_i */
INLINE void velocity_K(int K, Robot *r, int i, double qd) {
    double h[6];
    double *v = r->v[i];
    int off = r->prismatic[i] ? 0 : 3, ak = r->ak[i];
    if (i == 0) memset(v, 0, 6 * sizeof(double));
    else motion_inv_K(K, &r->X[i], r->v[i - 1], v);
    if (ak >= 0) {
        v[off + ak] += qd;
        cross_m_axis(v, r->prismatic[i], ak, qd, r->c[i]);
    } else {
        double vJ[6];
        S_times(r, i, qd, vJ);
        for (int k = 0; k < 6; k++) v[k] += vJ[k];
        cross_m(v, vJ, r->c[i]);
    }
    body_vec(&r->I[i], v, h);
    cross_f(v, h, r->b[i]);
}

/* pass 2 at joint i (inertias): U_i = IA_i S_i, D_i = S_i^T U_i; for i > 0 the
 * articulated inertia Ia = IA_i - U_i U_i^T / D_i, t_i = Ia c_i and Ia moved
 * into IA_{i-1} */
INLINE void articulated_K(int K, Robot *r, int i) {
    const Inertia *IA = &r->IA[i];
    double *U = r->U[i];
    const double *a = r->axis[i], *M = IA->M, *H = IA->H, *J = IA->J;
    int ak = r->ak[i];
    if (r->prismatic[i]) {  /* U = (M a, H^T a) */
        if (ak >= 0)
            for (int row = 0; row < 3; row++) { U[row] = M[SYM[row][ak]]; U[3 + row] = H[3 * ak + row]; }
        else
            for (int row = 0; row < 3; row++) {
                U[row] = M[SYM[row][0]] * a[0] + M[SYM[row][1]] * a[1] + M[SYM[row][2]] * a[2];
                U[3 + row] = H[row] * a[0] + H[3 + row] * a[1] + H[6 + row] * a[2];
            }
    } else {                /* U = (H a, J a) */
        if (ak >= 0)
            for (int row = 0; row < 3; row++) { U[row] = H[3 * row + ak]; U[3 + row] = J[SYM[row][ak]]; }
        else
            for (int row = 0; row < 3; row++) {
                U[row] = H[3 * row] * a[0] + H[3 * row + 1] * a[1] + H[3 * row + 2] * a[2];
                U[3 + row] = J[SYM[row][0]] * a[0] + J[SYM[row][1]] * a[1] + J[SYM[row][2]] * a[2];
            }
    }
    r->D[i] = S_dot(r, i, U);
    if (i == 0) return;
    Inertia Ia;
    double invD = r->invD[i] = 1.0 / r->D[i];
    const double *Ul = U, *Uw = U + 3;
#pragma GCC unroll 3
    for (int x = 0; x < 3; x++) {
        double sl = Ul[x] * invD, sw = Uw[x] * invD;
#pragma GCC unroll 3
        for (int y = x; y < 3; y++) {
            Ia.M[SYM[x][y]] = M[SYM[x][y]] - sl * Ul[y];
            Ia.J[SYM[x][y]] = J[SYM[x][y]] - sw * Uw[y];
        }
        for (int y = 0; y < 3; y++) Ia.H[3 * x + y] = H[3 * x + y] - sl * Uw[y];
    }
    inertia_vec(&Ia, r->c[i], r->t[i]);
    inertia_to_parent_K(K, &r->X[i], &Ia, &r->IA[i - 1]);
}

/* Joint transforms (and poses r->oM with with_oM), link velocities r->v, bias
 * accelerations r->c and forces r->b, articulated inertias and their U_i, D_i
 * and articulated bias terms r->t = Ia_i c_i. */
static void aba_motion(Robot *r, const double *q, const double *qd, int with_oM) {
    r->motion_at_state = 0;
    kinematics(r, q, with_oM);
    for (int i = 0; i < NJ; i++) {
        BY_K(r->xk[i], velocity_K, r, i, qd[i])
    }
    memcpy(r->IA, r->Ib, sizeof r->IA);
    for (int i = NJ - 1; i >= 0; i--) BY_K(r->xk[i], articulated_K, r, i)
}

/* pass 2 at joint i (bias forces): u_i = tau_i - S_i^T pA_i; pA_i + t_i + U_i u_i / D_i moved into pA_{i-1} */
INLINE void bias_force_K(int K, Robot *r, int i) {
    const double *U = r->U[i];
    r->u[i] = r->tau[i] - S_dot(r, i, r->pA[i]);
    if (i == 0) return;
    double pa[6], pp[6], invD = r->invD[i];
    for (int k = 0; k < 6; k++) pa[k] = r->pA[i][k] + r->t[i][k] + U[k] * r->u[i] * invD;
    force_act_K(K, &r->X[i], pa, pp);
    for (int k = 0; k < 6; k++) r->pA[i - 1][k] += pp[k];
}

/* pass 3 at joint i: qdd_i = (u_i - U_i^T a'_i) / D_i with a'_i = X_i^-1 a_{i-1} + c_i; a_i = a'_i + S_i qdd_i */
INLINE void acceleration_K(int K, Robot *r, int i, const double *a_parent) {
    double ap[6];
    const double *U = r->U[i];
    motion_inv_K(K, &r->X[i], a_parent, ap);
    for (int k = 0; k < 6; k++) ap[k] += r->c[i][k];
    double qdd = r->qdd[i] = (r->u[i] - (U[0] * ap[0] + U[1] * ap[1] + U[2] * ap[2]
                                         + U[3] * ap[3] + U[4] * ap[4] + U[5] * ap[5])) / r->D[i];
    int off = r->prismatic[i] ? 0 : 3, ak = r->ak[i];
    if (ak >= 0) ap[off + ak] += qdd;
    else
        for (int k = 0; k < 3; k++) ap[off + k] += r->axis[i][k] * qdd;
    memcpy(r->a[i], ap, sizeof ap);
}

/* Joint accelerations r->qdd and link accelerations r->a (including the
 * fictitious -g) under r->tau, F_ext and gravity g, after aba_motion (with
 * poses when F_ext is not zero). With F_ext exactly zero (no_fext), r->fext
 * is zero. */
static void aba_forces(const ModelInstance *m, Robot *r, int no_fext) {
    if (no_fext) memset(r->fext, 0, sizeof r->fext);
    else external_wrench(m, r);
    memcpy(r->pA, r->b, sizeof r->pA);
    for (int k = 0; k < 6; k++) r->pA[NJ - 1][k] -= r->fext[k];
    for (int i = NJ - 1; i >= 0; i--) BY_K(r->xk[i], bias_force_K, r, i)
    double a0[6] = {-m->r[VR_g_1], -m->r[VR_g_1 + 1], -m->r[VR_g_1 + 2], 0, 0, 0};
    for (int i = 0; i < NJ; i++) BY_K(r->xk[i], acceleration_K, r, i, i == 0 ? a0 : r->a[i - 1])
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
    /* model_step reads no outputs and recomputes the joint forces and the
     * dynamics from the inputs (at the state model_outputs saw, only the
     * force passes); the outputs at the new inputs are made after the step. */
    m->outputs_before_step = 0;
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
        body_vec(&r->I[i], r->a[i], r->f[i]);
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
