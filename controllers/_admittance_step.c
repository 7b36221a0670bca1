/* The arithmetic of controllers.admittance.CartesianAdmittance's step (seed 002 eq. 21-28),
 * compiled by cosim.native.compiled_library and called through ctypes.
 *
 * Pinocchio does every kinematic and dynamic evaluation (frame placement and Jacobian,
 * CRBA, RNEA's gravity forces, the joints' velocities and accelerations, the centroidal map and
 * its time variation); this file reads pinocchio's outputs where they live (strided views
 * of its Data, located once in reset) and does the small dense algebra in between: the
 * Newton steps of q_d = f^-1(x_d), the double-diagonalisation damping D (generalized
 * symmetric eigenproblem by Cholesky and Jacobi rotations), the joint PD law (25), the
 * outer loop's M_c, Lambda_c, mu_1 x_d', M_a and right-hand side (21)-(24), the corrected
 * stiffness of (28), and the zero-order-hold exponential (Pade approximant with scaling and
 * squaring, Higham, "The scaling and squaring method for the matrix exponential revisited",
 * SIAM J. Matrix Anal. Appl. 26(4), 2005). Every result agrees with numpy/scipy/LAPACK's
 * to rounding; tests/test_admittance_fast_step.py compares the step with the
 * straightforward one (tests/reference_controllers.py).
 *
 * Matrices of this file are row-major; a `view` is pinocchio's memory with element strides.
 */
#include <math.h>
#include <string.h>

#define NMAX 6
#define BMAX (3 * NMAX)
#define RMAX 4 /* joints whose parent is the universe */

typedef struct {
    const double *p;
    long rs, cs; /* element strides of rows and columns */
} view;

#define AT(v, i, j) ((v).p[(long)(i) * (v).rs + (long)(j) * (v).cs])

typedef struct {
    /* parameters (set in reset) */
    long n, nroots, task; /* task: 0 planar_xz, 1 planar_xy, 2 position */
    long rows[NMAX];
    long corrected, g_b_at_q_d;
    double dt, two_zeta;
    double Md[NMAX * NMAX], Dd[NMAX], Kd[NMAX], P[NMAX];
    /* pinocchio's data and the step's buffers */
    view M, g, R_ee, t_ee, Ag, dAg, com;
    view liMi_R[RMAX], liMi_t[RMAX], f[RMAX];
    view v_j, a_j, R_j; /* the frame's joint: spatial velocity and acceleration (its frame), orientation */
    double p_jf[3];     /* the frame's origin in its joint's frame */
    const double *q, *dq, *F_b, *J6; /* J6: (6, n) row-major copy of pinocchio's frame Jacobian */
    double *q_d, *qd_dot, *s, *x0, *x, *x_d, *tau;
    /* state between calls */
    long started, have_x0, J_valid;
    double J[NMAX * NMAX], pose[NMAX], D[NMAX * NMAX], g_q[NMAX], g_b_q[6], p_ee[3];
} adm_ctx;

/* -- small dense algebra ------------------------------------------------- */

/* Solve A X = B for X (n x n A, n x m B, row-major), LU with partial pivoting; A and B overwritten, X in B. */
static void lu_solve(long n, double *A, double *B, long m) {
    for (long k = 0; k < n; k++) {
        long piv = k;
        double best = fabs(A[k * n + k]);
        for (long i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > best) best = fabs(A[i * n + k]), piv = i;
        if (piv != k) {
            for (long j = 0; j < n; j++) { double t = A[k * n + j]; A[k * n + j] = A[piv * n + j]; A[piv * n + j] = t; }
            for (long j = 0; j < m; j++) { double t = B[k * m + j]; B[k * m + j] = B[piv * m + j]; B[piv * m + j] = t; }
        }
        for (long i = k + 1; i < n; i++) {
            double l = A[i * n + k] / A[k * n + k];
            for (long j = k + 1; j < n; j++) A[i * n + j] -= l * A[k * n + j];
            for (long j = 0; j < m; j++) B[i * m + j] -= l * B[k * m + j];
        }
    }
    for (long k = n - 1; k >= 0; k--)
        for (long j = 0; j < m; j++) {
            double v = B[k * m + j];
            for (long i = k + 1; i < n; i++) v -= A[k * n + i] * B[i * m + j];
            B[k * m + j] = v / A[k * n + k];
        }
}

/* x = A^-1 b for a row-major n x n A (A kept). */
static void solve_vec(long n, const double *A, const double *b, double *x) {
    double a[NMAX * NMAX];
    memcpy(a, A, sizeof(double) * n * n);
    memcpy(x, b, sizeof(double) * n);
    lu_solve(n, a, x, 1);
}

static void matmul(long n, long k, long m, const double *A, const double *B, double *C) {
    for (long i = 0; i < n; i++)
        for (long j = 0; j < m; j++) {
            double v = 0.0;
            for (long l = 0; l < k; l++) v += A[i * k + l] * B[l * m + j];
            C[i * m + j] = v;
        }
}

/* Lower Cholesky factor of a symmetric positive definite A (row-major, lower triangle read); 1 if not PD. */
static int cholesky(long n, const double *A, double *L) {
    memset(L, 0, sizeof(double) * n * n);
    for (long j = 0; j < n; j++) {
        double d = A[j * n + j];
        for (long k = 0; k < j; k++) d -= L[j * n + k] * L[j * n + k];
        if (d <= 0.0) return 1; /* a nan goes on, as numpy's eigvalsh test does: the run then stops as diverged */
        d = sqrt(d);
        L[j * n + j] = d;
        for (long i = j + 1; i < n; i++) {
            double v = A[i * n + j];
            for (long k = 0; k < j; k++) v -= L[i * n + k] * L[j * n + k];
            L[i * n + j] = v / d;
        }
    }
    return 0;
}

/* Eigen-decomposition A = Y diag(w) Y^T of a symmetric n x n A (destroyed) by cyclic Jacobi rotations. */
static void jacobi_eigen(long n, double *A, double *w, double *Y) {
    memset(Y, 0, sizeof(double) * n * n);
    for (long i = 0; i < n; i++) Y[i * n + i] = 1.0;
    for (int sweep = 0; sweep < 60; sweep++) {
        double off = 0.0, diag = 0.0;
        for (long i = 0; i < n; i++) {
            diag += A[i * n + i] * A[i * n + i];
            for (long j = i + 1; j < n; j++) off += A[i * n + j] * A[i * n + j];
        }
        if (off <= 1e-36 * diag) break;
        for (long p = 0; p < n; p++)
            for (long r = p + 1; r < n; r++) {
                double apr = A[p * n + r];
                if (apr == 0.0) continue;
                double theta = (A[r * n + r] - A[p * n + p]) / (2.0 * apr);
                double t = (theta >= 0.0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), sn = t * c;
                for (long k = 0; k < n; k++) { /* A <- A G */
                    double akp = A[k * n + p], akr = A[k * n + r];
                    A[k * n + p] = c * akp - sn * akr;
                    A[k * n + r] = sn * akp + c * akr;
                }
                for (long k = 0; k < n; k++) { /* A <- G^T A */
                    double apk = A[p * n + k], ark = A[r * n + k];
                    A[p * n + k] = c * apk - sn * ark;
                    A[r * n + k] = sn * apk + c * ark;
                }
                A[p * n + r] = A[r * n + p] = 0.0;
                for (long k = 0; k < n; k++) {
                    double ykp = Y[k * n + p], ykr = Y[k * n + r];
                    Y[k * n + p] = c * ykp - sn * ykr;
                    Y[k * n + r] = sn * ykp + c * ykr;
                }
            }
    }
    for (long i = 0; i < n; i++) w[i] = A[i * n + i];
}

/* e^A of an m x m A (row-major) into E: Pade approximant of the lowest order that the 1-norm allows
 * (Higham 2005, Table 2.3's theta_m), scaling and squaring beyond theta_13. */
static void expm(long m, const double *A, double *E) {
    static const double theta[5] = {1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1,
                                    2.097847961257068e0, 5.371920351148152e0};
    static const int orders[5] = {3, 5, 7, 9, 13};
    static const double b[5][14] = {
        {120., 60., 12., 1.},
        {30240., 15120., 3360., 420., 30., 1.},
        {17297280., 8648640., 1995840., 277200., 25200., 1512., 56., 1.},
        {17643225600., 8821612800., 2075673600., 302702400., 30270240., 2162160., 110880., 3960., 90., 1.},
        {64764752532480000., 32382376266240000., 7771770303897600., 1187353796428800., 129060195264000.,
         10559470521600., 670442572800., 33522128640., 1323241920., 40840800., 960960., 16380., 182., 1.}};
    double norm = 0.0;
    for (long j = 0; j < m; j++) {
        double c = 0.0;
        for (long i = 0; i < m; i++) c += fabs(A[i * m + j]);
        if (c > norm) norm = c;
    }
    int which = 4, squarings = 0;
    for (int k = 0; k < 4; k++)
        if (norm <= theta[k]) { which = k; break; }
    double scale = 1.0;
    if (which == 4 && norm > theta[4]) {
        squarings = (int)ceil(log2(norm / theta[4]));
        scale = ldexp(1.0, -squarings);
    }
    const double *c = b[which];
    int order = orders[which];
    double X[BMAX * BMAX], P2[BMAX * BMAX], Pk[BMAX * BMAX], T[BMAX * BMAX], U[BMAX * BMAX], V[BMAX * BMAX];
    long mm = m * m;
    for (long i = 0; i < mm; i++) X[i] = A[i] * scale;
    matmul(m, m, m, X, X, P2);
    /* U = X (c1 I + c3 X^2 + ...), V = c0 I + c2 X^2 + ...: powers of X^2 */
    for (long i = 0; i < mm; i++) { T[i] = 0.0; V[i] = 0.0; }
    for (long i = 0; i < m; i++) { T[i * m + i] = c[1]; V[i * m + i] = c[0]; }
    memcpy(Pk, P2, sizeof(double) * mm);
    for (int k = 2; k <= order; k += 2) {
        for (long i = 0; i < mm; i++) {
            V[i] += c[k] * Pk[i];
            if (k + 1 <= order) T[i] += c[k + 1] * Pk[i];
        }
        if (k + 2 <= order) {
            matmul(m, m, m, Pk, P2, U);
            memcpy(Pk, U, sizeof(double) * mm);
        }
    }
    matmul(m, m, m, X, T, U);
    double Q[BMAX * BMAX];
    for (long i = 0; i < mm; i++) { Q[i] = V[i] - U[i]; E[i] = V[i] + U[i]; }
    lu_solve(m, Q, E, m);
    for (int k = 0; k < squarings; k++) {
        matmul(m, m, m, E, E, T);
        memcpy(E, T, sizeof(double) * mm);
    }
}

/* -- pinocchio's outputs ------------------------------------------------- */

/* Task coordinates of the frame where pinocchio last placed it (eq. 19). */
static void frame_pose(const adm_ctx *c, double *x) {
    double t0 = AT(c->t_ee, 0, 0), t1 = AT(c->t_ee, 1, 0), t2 = AT(c->t_ee, 2, 0);
    if (c->task == 0) {
        x[0] = t0, x[1] = t2, x[2] = atan2(AT(c->R_ee, 0, 2), AT(c->R_ee, 0, 0));
    } else if (c->task == 1) {
        x[0] = t0, x[1] = t1, x[2] = atan2(AT(c->R_ee, 1, 0), AT(c->R_ee, 0, 0));
    } else {
        x[0] = t0, x[1] = t1, x[2] = t2;
    }
}

/* The forces the root joints carry after pinocchio's last RNEA (-base_wrench): sum of liMi.act(f_i). */
static void root_wrench(const adm_ctx *c, double *w) {
    for (int k = 0; k < 6; k++) w[k] = 0.0;
    for (long r = 0; r < c->nroots; r++) {
        double fl[3], fa[3], p[3];
        for (int i = 0; i < 3; i++) {
            fl[i] = fa[i] = 0.0;
            p[i] = AT(c->liMi_t[r], i, 0);
        }
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                fl[i] += AT(c->liMi_R[r], i, j) * AT(c->f[r], j, 0);
                fa[i] += AT(c->liMi_R[r], i, j) * AT(c->f[r], j + 3, 0);
            }
        w[0] += fl[0], w[1] += fl[1], w[2] += fl[2];
        w[3] += fa[0] + p[1] * fl[2] - p[2] * fl[1];
        w[4] += fa[1] + p[2] * fl[0] - p[0] * fl[2];
        w[5] += fa[2] + p[0] * fl[1] - p[1] * fl[0];
    }
}

/* The task rows of the frame Jacobian pinocchio last computed (J6), and the frame's pose. */
static void take_jacobian(adm_ctx *c) {
    long n = c->n;
    for (long i = 0; i < n; i++)
        for (long j = 0; j < n; j++) c->J[i * n + j] = c->J6[c->rows[i] * n + j];
    frame_pose(c, c->pose);
}

/* The frame's classical acceleration, LOCAL_WORLD_ALIGNED (pinocchio's getFrameClassicalAcceleration)
 * after forwardKinematics(q, v, a): with the joint's (v, w), (a, alpha) in its own frame and R its
 * orientation, R (a + alpha x p) + (R w) x (R (v + w x p)), and R alpha. */
static void frame_classical_acceleration(const adm_ctx *c, double *acc) {
    const double *p = c->p_jf;
    double v[3], a[3], w[3], al[3];
    for (int i = 0; i < 3; i++)
        v[i] = AT(c->v_j, i, 0), w[i] = AT(c->v_j, i + 3, 0), a[i] = AT(c->a_j, i, 0), al[i] = AT(c->a_j, i + 3, 0);
    double vp[3] = {v[0] + (w[1] * p[2] - w[2] * p[1]), v[1] + (w[2] * p[0] - w[0] * p[2]),
                    v[2] + (w[0] * p[1] - w[1] * p[0])};
    double ap[3] = {a[0] + (al[1] * p[2] - al[2] * p[1]), a[1] + (al[2] * p[0] - al[0] * p[2]),
                    a[2] + (al[0] * p[1] - al[1] * p[0])};
    double vw[3], ww[3];
    for (int i = 0; i < 3; i++) {
        vw[i] = ww[i] = acc[i] = acc[i + 3] = 0.0;
        for (int k = 0; k < 3; k++) {
            double r = AT(c->R_j, i, k);
            vw[i] += r * vp[k], ww[i] += r * w[k], acc[i] += r * ap[k], acc[i + 3] += r * al[k];
        }
    }
    acc[0] += ww[1] * vw[2] - ww[2] * vw[1];
    acc[1] += ww[2] * vw[0] - ww[0] * vw[2];
    acc[2] += ww[0] * vw[1] - ww[1] * vw[0];
}

/* -- the step's three parts ---------------------------------------------- */

/* After pinocchio's frame placement, CRBA and gravity torque at the measured q: the pose x, g(q),
 * g_b(q), the damping D of eq. (25), the set-point x_d (and the state on the first step), and,
 * with `newton` > 0 and the last step's J(q_d), f(q_d) kept, the first Newton step of
 * q_d = f^-1(x_d) from them. Returns the number of Newton steps taken (0 or 1). */
static void newton_step(adm_ctx *c);

long adm_begin(adm_ctx *c, long newton) {
    long n = c->n;
    frame_pose(c, c->x);
    for (long i = 0; i < n; i++) c->g_q[i] = AT(c->g, i, 0);
    root_wrench(c, c->g_b_q);
    /* D = Q diag(2 zeta w) Q^T with V^T M V = I, V^T P V = diag(w^2), Q = M V: with M = L L^T and
     * L^-1 P L^-T = Y diag(w^2) Y^T, Q = L Y */
    double M[NMAX * NMAX], L[NMAX * NMAX], Linv[NMAX * NMAX], C[NMAX * NMAX], Y[NMAX * NMAX], w2[NMAX];
    for (long i = 0; i < n; i++)
        for (long j = 0; j < n; j++) M[i * n + j] = i <= j ? AT(c->M, i, j) : AT(c->M, j, i); /* CRBA's upper triangle */
    if (cholesky(n, M, L)) {
        for (long i = 0; i < n * n; i++) c->D[i] = NAN;
    } else {
        memset(Linv, 0, sizeof(double) * n * n);
        for (long i = 0; i < n; i++) Linv[i * n + i] = 1.0;
        memcpy(C, L, sizeof(double) * n * n);
        lu_solve(n, C, Linv, n);
        for (long i = 0; i < n; i++) /* C = Linv P Linv^T */
            for (long j = 0; j < n; j++) {
                double v = 0.0;
                for (long k = 0; k < n; k++) v += Linv[i * n + k] * c->P[k] * Linv[j * n + k];
                C[i * n + j] = v;
            }
        for (long i = 0; i < n; i++) /* exactly symmetric */
            for (long j = 0; j < i; j++) C[i * n + j] = C[j * n + i];
        jacobi_eigen(n, C, w2, Y);
        double Q[NMAX * NMAX], d[NMAX];
        matmul(n, n, n, L, Y, Q);
        for (long k = 0; k < n; k++) d[k] = c->two_zeta * sqrt(w2[k]);
        for (long i = 0; i < n; i++)
            for (long j = 0; j < n; j++) {
                double v = 0.0;
                for (long k = 0; k < n; k++) v += Q[i * n + k] * d[k] * Q[j * n + k];
                c->D[i * n + j] = v;
            }
    }
    if (!c->started) {
        memcpy(c->q_d, c->q, sizeof(double) * n);
        if (!c->have_x0) memcpy(c->x0, c->x, sizeof(double) * n), c->have_x0 = 1;
        for (long i = 0; i < n; i++) c->s[i] = c->x[i] - c->x0[i];
        c->started = 1, c->J_valid = 0;
    }
    for (long i = 0; i < n; i++) c->x_d[i] = c->x0[i] + c->s[i];
    if (newton <= 0 || !c->J_valid) return 0;
    newton_step(c);
    return 1;
}

/* One Newton step of q_d = f^-1(x_d) from c->J and c->pose. */
static void newton_step(adm_ctx *c) {
    long n = c->n;
    double err[NMAX], dq[NMAX];
    for (long i = 0; i < n; i++) err[i] = c->x_d[i] - c->pose[i];
    solve_vec(n, c->J, err, dq);
    for (long i = 0; i < n; i++) c->q_d[i] += dq[i];
    c->J_valid = 0;
}

/* A Newton step after pinocchio computed J6 and placed the frame at q_d. */
void adm_newton(adm_ctx *c) {
    take_jacobian(c);
    newton_step(c);
}

/* After the frame Jacobian at the final q_d: q_d' = J^-1 x_d' and the joint torque of eq. (25). */
void adm_inner(adm_ctx *c) {
    long n = c->n;
    take_jacobian(c);
    c->J_valid = 1; /* the next step's first Newton step starts from these */
    for (int i = 0; i < 3; i++) c->p_ee[i] = AT(c->t_ee, i, 0);
    solve_vec(n, c->J, c->s + n, c->qd_dot);
    for (long i = 0; i < n; i++) {
        double v = 0.0;
        for (long j = 0; j < n; j++) v += c->D[i * n + j] * (c->qd_dot[j] - c->dq[j]);
        c->tau[i] = c->P[i] * (c->q_d[i] - c->q[i]) + v + c->g_q[i];
    }
}

/* After forwardKinematics at (q_d, q_d', 0), the centroidal map and its time
 * variation at (q_d, q_d') (and, for g_b_at q_d, RNEA's gravity forces at q_d): the outer loop,
 * eq. (21)-(24)/(28), integrated over one period. Returns 1 if P - J^T Kd J is not positive definite. */
long adm_outer(adm_ctx *c) {
    long n = c->n;
    /* M_c and C_1 q_d': the momentum map and its rate about the world origin, from the centre of
     * mass's (h_O = (l, k_G + c x l); d/dt (c x l) = c x l' since c' x l = 0) */
    double com[3] = {AT(c->com, 0, 0), AT(c->com, 1, 0), AT(c->com, 2, 0)};
    double Mc[6 * NMAX], C1[6], lin[3] = {0.0, 0.0, 0.0}, ang[3] = {0.0, 0.0, 0.0};
    for (long j = 0; j < n; j++) {
        double a0 = AT(c->Ag, 0, j), a1 = AT(c->Ag, 1, j), a2 = AT(c->Ag, 2, j);
        Mc[0 * n + j] = a0, Mc[1 * n + j] = a1, Mc[2 * n + j] = a2;
        Mc[3 * n + j] = AT(c->Ag, 3, j) + (com[1] * a2 - com[2] * a1);
        Mc[4 * n + j] = AT(c->Ag, 4, j) + (com[2] * a0 - com[0] * a2);
        Mc[5 * n + j] = AT(c->Ag, 5, j) + (com[0] * a1 - com[1] * a0);
        for (int i = 0; i < 3; i++) {
            lin[i] += AT(c->dAg, i, j) * c->qd_dot[j];
            ang[i] += AT(c->dAg, i + 3, j) * c->qd_dot[j];
        }
    }
    C1[0] = lin[0], C1[1] = lin[1], C1[2] = lin[2];
    C1[3] = ang[0] + (com[1] * lin[2] - com[2] * lin[1]);
    C1[4] = ang[1] + (com[2] * lin[0] - com[0] * lin[2]);
    C1[5] = ang[2] + (com[0] * lin[1] - com[1] * lin[0]);
    double g_b[6];
    if (c->g_b_at_q_d) root_wrench(c, g_b);
    else memcpy(g_b, c->g_b_q, sizeof g_b);
    /* Lambda_c = M_c J^-1, eq. (21): solve J^T Lambda_c^T = M_c^T */
    double Jt[NMAX * NMAX], LcT[NMAX * 6], Lc[6 * NMAX];
    for (long i = 0; i < n; i++)
        for (long j = 0; j < n; j++) Jt[i * n + j] = c->J[j * n + i];
    for (long i = 0; i < n; i++)
        for (int k = 0; k < 6; k++) LcT[i * 6 + k] = Mc[k * n + i];
    lu_solve(n, Jt, LcT, 6);
    for (int k = 0; k < 6; k++)
        for (long i = 0; i < n; i++) Lc[k * n + i] = LcT[i * 6 + k];
    /* mu_1 x_d' = C_1 q_d' - Lambda_c J' q_d'; the wrench moved to the end-effector, task rows (J_b^-T) */
    double acc[6], w[6], rhs[NMAX], Ma[NMAX * NMAX];
    frame_classical_acceleration(c, acc); /* J' q_d' */
    for (int k = 0; k < 6; k++) {
        double v = 0.0;
        for (long i = 0; i < n; i++) v += Lc[k * n + i] * acc[c->rows[i]];
        w[k] = c->F_b[k] + g_b[k] + (C1[k] - v);
    }
    const double *p = c->p_ee;
    for (long i = 0; i < n; i++) {
        long r = c->rows[i];
        /* row r of [[I, 0], [-[p]x, I]]: m_p = m - p x f */
        double t[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
        t[r] = 1.0;
        if (r == 3) t[1] = p[2], t[2] = -p[1];
        if (r == 4) t[0] = -p[2], t[2] = p[0];
        if (r == 5) t[0] = p[1], t[1] = -p[0];
        double v = 0.0;
        for (int k = 0; k < 6; k++) v += t[k] * w[k];
        rhs[i] = v;
        for (long j = 0; j < n; j++) {
            double u = 0.0;
            for (int k = 0; k < 6; k++) u += t[k] * Lc[k * n + j];
            Ma[i * n + j] = c->Md[i * n + j] - u;
        }
    }
    /* K: Kd (law 24) or Kd + Kd J (P - J^T Kd J)^-1 J^T Kd (law 28) */
    double K[NMAX * NMAX];
    memset(K, 0, sizeof K);
    if (c->corrected) {
        double S[NMAX * NMAX], L[NMAX * NMAX], X[NMAX * NMAX];
        for (long i = 0; i < n; i++)
            for (long j = 0; j < n; j++) {
                double v = 0.0;
                for (long k = 0; k < n; k++) v += c->J[k * n + i] * c->Kd[k] * c->J[k * n + j];
                S[i * n + j] = (i == j ? c->P[i] : 0.0) - v;
                X[i * n + j] = c->J[j * n + i] * c->Kd[j]; /* J^T Kd */
            }
        for (long i = 0; i < n; i++)
            for (long j = 0; j < i; j++) S[i * n + j] = S[j * n + i] = 0.5 * (S[i * n + j] + S[j * n + i]);
        if (cholesky(n, S, L)) return 1;
        lu_solve(n, S, X, n);
        for (long i = 0; i < n; i++)
            for (long j = 0; j < n; j++) {
                double v = 0.0;
                for (long k = 0; k < n; k++) v += c->J[i * n + k] * X[k * n + j];
                K[i * n + j] = (i == j ? c->Kd[i] : 0.0) + c->Kd[i] * v;
            }
    } else {
        for (long i = 0; i < n; i++) K[i * n + i] = c->Kd[i];
    }
    /* zero-order hold: e^{[[0, I, 0], [-Ma^-1 K, -Ma^-1 Dd, Ma^-1], [0, 0, 0]] dt} */
    long m = 3 * n;
    double Minv[NMAX * NMAX], A[BMAX * BMAX], E[BMAX * BMAX];
    memset(Minv, 0, sizeof Minv);
    for (long i = 0; i < n; i++) Minv[i * n + i] = 1.0;
    lu_solve(n, Ma, Minv, n);
    memset(A, 0, sizeof(double) * m * m);
    for (long i = 0; i < n; i++) {
        A[i * m + n + i] = c->dt;
        for (long j = 0; j < n; j++) {
            double mk = 0.0;
            for (long k = 0; k < n; k++) mk += Minv[i * n + k] * K[k * n + j];
            A[(n + i) * m + j] = -mk * c->dt;
            A[(n + i) * m + n + j] = -Minv[i * n + j] * c->Dd[j] * c->dt;
            A[(n + i) * m + 2 * n + j] = Minv[i * n + j] * c->dt;
        }
    }
    expm(m, A, E);
    double s_new[2 * NMAX];
    for (long i = 0; i < 2 * n; i++) {
        double v = 0.0;
        for (long j = 0; j < 2 * n; j++) v += E[i * m + j] * c->s[j];
        for (long j = 0; j < n; j++) v += E[i * m + 2 * n + j] * rhs[j];
        s_new[i] = v;
    }
    memcpy(c->s, s_new, sizeof(double) * 2 * n);
    return 0;
}

long adm_ctx_size(void) { return (long)sizeof(adm_ctx); }
