/* The arithmetic of controllers.opspace.OpSpace's step with a trocar (seed 001 eq. 40-49),
 * compiled by cosim.native.compiled_library and called through ctypes.
 *
 * Pinocchio does every kinematic and dynamic evaluation (M^-1, the non-linear effects and
 * gravity, the joints' placements, velocities and classical accelerations at qdd = 0, the
 * joint Jacobians); this file reads their results where pinocchio keeps them (the context
 * holds the addresses of data.Minv, data.nle, data.g, data.J, data.oMi[j], data.v[j] and
 * data.a[j] of the tool's joint j, set once in OpSpace.reset), nothing is copied. It then
 * forms the tool frame's quantities as pinocchio's getFrameJacobian, getFrameVelocity and
 * getFrameClassicalAcceleration do in LOCAL_WORLD_ALIGNED (pinocchio/algorithm/frames.hxx,
 * jacobian.hxx: oMf = oMi placement, J_f = J with its linear rows minus t_f x the angular
 * ones, v_f = R_i (v + w x t_p), a_f = R_i (a + alpha x t_p) + w_f x v_f), the same
 * operations in the same order, and does the small dense algebra of the step
 * (OpSpace.step's docstring): the trocar point P_null and d_tr
 * (eq. 41-43), A = [J; J_n] with J_n = J_v - [r]x J_w for the null robot's point o + r
 * (footnote 7), G = A M^-1 [A^T, v, g, tau_0], Lambda = (J M^-1 J^T)^-1 (eq. 5), the task
 * force of eq. (12) with (6) and (8), the null robot's force (eq. 47, 48, its Lambda_n or
 * the projected (J_n M^-1 N^T J_n^T)^-1) and the torque A^T coef + tau_0 (eq. 49).
 * ops_begin stops where the null robot's command f*_null is needed (a position AOB per
 * null axis, seed 001 Fig. 5, steps in Python between the two calls); ops_end finishes the
 * step; ops_step is both, for the null robot's PD (computed here). The result agrees with
 * the straightforward step (tests/reference_controllers.py RefOpSpace) to rounding,
 * tests/test_controller_fast_paths.py.
 *
 * The context's own matrices are row-major; pinocchio's (Eigen's) are column-major but data.Minv.
 */
#include <math.h>

#define NMAX 8 /* joints */
#define KMAX 6 /* rows of A: 3 task + up to 3 null */
#define BCOLS (KMAX + 3)

typedef struct {
    /* parameters (set in reset) */
    long n, k, nn;        /* joints, rows of A (3 + nn), null axes */
    long axes[3];         /* the null robot's task rows */
    long gravity, null_pd, projected, compensate;
    double joint_damping, K1_null, K2_null;
    double trocar[3];
    double t_p[3];            /* the tool frame's placement in its joint: translation */
    double R_p[9];            /* and rotation, row-major */
    double base[3];           /* the instrument's base point in the tool frame (instrument_base) */
    long support[NMAX];       /* 1 for the columns of the joints that move the tool's joint */
    /* pinocchio's results, where pinocchio keeps them (column-major) */
    const double *Minv;       /* data.Minv, n x n, row-major (pinocchio's RowMatrixXs): its upper triangle is read */
    const double *v;          /* non-linear effects without gravity at (q, qd): data.nle of the g = 0 model */
    const double *g;          /* data.g, gravity torques (read with gravity only) */
    const double *J;          /* data.J, 6 x n joint Jacobians, WORLD */
    const double *oMi;        /* data.oMi[j]: rotation (3 x 3), then translation */
    const double *vj, *aj;    /* data.v[j], data.a[j]: linear, angular, in joint j's frame */
    /* the step's inputs (copied in by OpSpace.step) */
    double qd[NMAX];
    /* the tool frame's quantities (ops_begin), LOCAL_WORLD_ALIGNED */
    double J6[6 * NMAX];      /* the frame's Jacobian, 6 x n, row-major */
    double acc[6];            /* the frame's classical acceleration at qdd = 0: linear, angular */
    double w[3];              /* the frame's angular velocity */
    double X[3];              /* the frame's origin (the task point) */
    double p_init[3];         /* the instrument's base point in the world */
    double f_t[3];            /* the task command f*_t (set before ops_end) */
    double f_hat[3];          /* contact force estimate (0 without use_f_hat) */
    double f_null[3];         /* the null command f*_null (ops_begin's PD, or set before ops_end) */
    /* outputs */
    double tau[NMAX];
    double xd_all[KMAX];      /* A qd: the task velocity, then the null point's */
    double p_null[3];
    double e[3];              /* P_null - trocar on the null axes (the null AOB's measurement) */
    double d_tr;
    /* between the two calls */
    double A[KMAX * NMAX];
    double G[KMAX * BCOLS];   /* A M^-1 [A^T, v, g, tau_0] */
    double tau0[NMAX];
    double a_p[3];            /* the null point's classical acceleration at qdd = 0 */
} ops_ctx;

long ops_ctx_size(void) { return (long)sizeof(ops_ctx); }

static double dot3(const double *u, const double *v) { return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]; }

/* The inverse of the m x m (m = 1, 2, 3) matrix a (row stride s) by its adjugate, into out (m x m). */
static void inv_small(long m, const double *a, long s, double *out) {
    if (m < 1) return; /* no null axes: nothing to invert */
    if (m == 1) {
        out[0] = 1.0 / a[0];
    } else if (m == 2) {
        double det = 1.0 / (a[0] * a[s + 1] - a[1] * a[s]);
        out[0] = a[s + 1] * det, out[1] = -a[1] * det, out[2] = -a[s] * det, out[3] = a[0] * det;
    } else {
        double A0 = a[0], B0 = a[1], C0 = a[2], D0 = a[s], E0 = a[s + 1], F0 = a[s + 2];
        double G0 = a[2 * s], H0 = a[2 * s + 1], I0 = a[2 * s + 2];
        double c00 = E0 * I0 - F0 * H0, c01 = F0 * G0 - D0 * I0, c02 = D0 * H0 - E0 * G0;
        double det = 1.0 / (A0 * c00 + B0 * c01 + C0 * c02);
        out[0] = c00 * det, out[1] = (C0 * H0 - B0 * I0) * det, out[2] = (B0 * F0 - C0 * E0) * det;
        out[3] = c01 * det, out[4] = (A0 * I0 - C0 * G0) * det, out[5] = (C0 * D0 - A0 * F0) * det;
        out[6] = c02 * det, out[7] = (B0 * G0 - A0 * H0) * det, out[8] = (A0 * E0 - B0 * D0) * det;
    }
}

static void cross3(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1], out[1] = a[2] * b[0] - a[0] * b[2], out[2] = a[0] * b[1] - a[1] * b[0];
}

/* out = R x, R column-major 3 x 3 (Eigen's) */
static void rot3(const double *R, const double *x, double *out) {
    for (int i = 0; i < 3; i++) out[i] = R[i] * x[0] + R[3 + i] * x[1] + R[6 + i] * x[2];
}

/* The tool frame's placement, Jacobian, angular velocity and classical acceleration (LOCAL_WORLD_ALIGNED)
   from pinocchio's joint quantities, as pinocchio computes them (the file's comment). */
static void frame_kinematics(ops_ctx *c) {
    const long n = c->n;
    const double *Ri = c->oMi, *ti = c->oMi + 9, *vj = c->vj, *aj = c->aj;
    double Rt[3], Rf[9], t[3];
    /* oMf = oMi * placement: R_f = R_i R_p (row-major here), t_f = t_i + R_i t_p */
    rot3(Ri, c->t_p, Rt);
    for (int i = 0; i < 3; i++) {
        c->X[i] = ti[i] + Rt[i];
        for (int j = 0; j < 3; j++)
            Rf[3 * i + j] = Ri[i] * c->R_p[j] + Ri[3 + i] * c->R_p[3 + j] + Ri[6 + i] * c->R_p[6 + j];
    }
    /* p_init = oMf.act(base) = R_f base + t_f */
    for (int i = 0; i < 3; i++)
        c->p_init[i] = (Rf[3 * i] * c->base[0] + Rf[3 * i + 1] * c->base[1] + Rf[3 * i + 2] * c->base[2]) + c->X[i];
    /* J_f: the supporting joints' columns of data.J, linear rows minus t_f x the angular ones */
    for (long j = 0; j < n; j++) {
        const double *col = c->J + 6 * j;
        double tw[3];
        cross3(c->X, col + 3, tw);
        for (int i = 0; i < 3; i++) {
            c->J6[i * n + j] = c->support[j] ? col[i] - tw[i] : 0.0;
            c->J6[(3 + i) * n + j] = c->support[j] ? col[3 + i] : 0.0;
        }
    }
    /* v_f = R_i (v + w x t_p), w_f = R_i w; a_f = R_i (a + alpha x t_p), alpha_f = R_i alpha; a_f += w_f x v_f */
    double s[3], vf[3], af[3], wv[3];
    cross3(vj + 3, c->t_p, s);
    for (int i = 0; i < 3; i++) s[i] = vj[i] + s[i];
    rot3(Ri, s, vf);
    rot3(Ri, vj + 3, c->w);
    cross3(aj + 3, c->t_p, s);
    for (int i = 0; i < 3; i++) s[i] = aj[i] + s[i];
    rot3(Ri, s, af);
    rot3(Ri, aj + 3, c->acc + 3);
    cross3(c->w, vf, wv);
    for (int i = 0; i < 3; i++) c->acc[i] = af[i] + wv[i];
}

void ops_begin(ops_ctx *c) {
    frame_kinematics(c);
    const long n = c->n, k = c->k, nn = c->nn;
    const double *X = c->X, *J6 = c->J6;
    /* P_null (eq. 41-42) and d_tr (eq. 43) */
    double u[3], e[3], cr[3];
    for (int i = 0; i < 3; i++) u[i] = c->p_init[i] - X[i], e[i] = X[i] - c->trocar[i];
    double uu = dot3(u, u), rho = -dot3(e, u) / uu;
    cr[0] = u[1] * e[2] - u[2] * e[1], cr[1] = u[2] * e[0] - u[0] * e[2], cr[2] = u[0] * e[1] - u[1] * e[0];
    c->d_tr = sqrt(dot3(cr, cr)) / sqrt(uu);
    double r[3];
    for (int i = 0; i < 3; i++) c->p_null[i] = X[i] + u[i] * rho, r[i] = c->p_null[i] - X[i];
    /* A = [J_v; rows of J_v - [r]x J_w], J_v, J_w the rows 0-2, 3-5 of J6 */
    const double ms[3][3] = {{0.0, r[2], -r[1]}, {-r[2], 0.0, r[0]}, {r[1], -r[0], 0.0}}; /* -[r]x */
    double *A = c->A;
    for (long j = 0; j < n; j++) {
        for (int i = 0; i < 3; i++) A[i * n + j] = J6[i * n + j];
        for (long i = 0; i < nn; i++) {
            const double *m = ms[c->axes[i]];
            A[(3 + i) * n + j] = J6[c->axes[i] * n + j] + m[0] * J6[3 * n + j] + m[1] * J6[4 * n + j] + m[2] * J6[5 * n + j];
        }
    }
    /* the null point's acceleration: a_p = a_o + alpha x r + w x (w x r) */
    const double *a_o = c->acc, *al = c->acc + 3, *w = c->w;
    double wr[3] = {w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]};
    c->a_p[0] = a_o[0] + (al[1] * r[2] - al[2] * r[1]) + (w[1] * wr[2] - w[2] * wr[1]);
    c->a_p[1] = a_o[1] + (al[2] * r[0] - al[0] * r[2]) + (w[2] * wr[0] - w[0] * wr[2]);
    c->a_p[2] = a_o[2] + (al[0] * r[1] - al[1] * r[0]) + (w[0] * wr[1] - w[1] * wr[0]);
    /* tau_0 = g - D qd (g = 0 without gravity) */
    for (long j = 0; j < n; j++) c->tau0[j] = (c->gravity ? c->g[j] : 0.0) - c->joint_damping * c->qd[j];
    /* Y = M^-1 [A^T, v, g, tau_0] (n x (k + 3)), G = A Y, A qd */
    double Y[NMAX * BCOLS];
    const long nb = k + 3;
    for (long i = 0; i < n; i++) {
        double mi[NMAX]; /* row i of M^-1 from its upper triangle (computeMinverse's) */
        for (long j = 0; j < n; j++) mi[j] = i <= j ? c->Minv[i * n + j] : c->Minv[j * n + i];
        for (long col = 0; col < nb; col++) {
            double s = 0.0;
            for (long j = 0; j < n; j++) {
                double b = col < k ? A[col * n + j] : col == k ? c->v[j] : col == k + 1 ? (c->gravity ? c->g[j] : 0.0)
                                                                                        : c->tau0[j];
                s += mi[j] * b;
            }
            Y[i * nb + col] = s;
        }
    }
    for (long i = 0; i < k; i++) {
        double s = 0.0;
        for (long j = 0; j < n; j++) s += A[i * n + j] * c->qd[j];
        c->xd_all[i] = s;
        for (long col = 0; col < nb; col++) {
            s = 0.0;
            for (long j = 0; j < n; j++) s += A[i * n + j] * Y[j * nb + col];
            c->G[i * nb + col] = s;
        }
    }
    for (long i = 0; i < nn; i++) {
        long a = c->axes[i];
        c->e[i] = c->p_null[a] - c->trocar[a];
        if (c->null_pd) /* critically damped PD of P_null's axes to the trocar's, at rest */
            c->f_null[i] = c->K1_null * (c->trocar[a] - c->p_null[a]) - c->K2_null * c->xd_all[3 + i];
    }
}

void ops_end(ops_ctx *c) {
    const long n = c->n, k = c->k, nn = c->nn, nb = k + 3;
    const double *G = c->G, *f_t = c->f_t, *f_hat = c->f_hat;
    /* Lambda (eq. 5) and eq. (12) with (6), (8): F_t = Lambda (f_t + J M^-1 (v + g) - Jdot qd) + f_hat */
    double Lam[9], b[3];
    inv_small(3, G, nb, Lam);
    for (int i = 0; i < 3; i++) b[i] = f_t[i] + G[i * nb + k] + G[i * nb + k + 1] - c->acc[i] - G[i * nb + k + 2];
    /* eq. (47): F_null = Lambda_null f*_null + V_null + f_hat, V_null = Lambda_n (J_n M^-1 v - Jdot_n qd),
       Lambda_n = (J_n M^-1 J_n^T)^-1 (footnote 7) */
    double Lam_n[9], c_n[3], F_null[3];
    const double *Gn = G + 3 * nb;
    inv_small(nn, Gn + 3, nb, Lam_n);
    for (long i = 0; i < nn; i++) c_n[i] = Gn[i * nb + k] - c->a_p[c->axes[i]];
    if (c->projected) { /* (J_n M^-1 N^T J_n^T)^-1 = (G_nn - G_nt Lambda G_tn)^-1 */
        double LG[3][3], S[9], Lam_p[9];
        for (int i = 0; i < 3; i++)
            for (long j = 0; j < nn; j++)
                LG[i][j] = Lam[3 * i] * G[3 + j] + Lam[3 * i + 1] * G[nb + 3 + j] + Lam[3 * i + 2] * G[2 * nb + 3 + j];
        for (long i = 0; i < nn; i++)
            for (long j = 0; j < nn; j++)
                S[i * nn + j] = Gn[i * nb + 3 + j] - (Gn[i * nb] * LG[0][j] + Gn[i * nb + 1] * LG[1][j] + Gn[i * nb + 2] * LG[2][j]);
        inv_small(nn, S, nn, Lam_p);
        for (long i = 0; i < nn; i++) {
            double s = 0.0;
            for (long j = 0; j < nn; j++) s += Lam_p[i * nn + j] * c->f_null[j] + Lam_n[i * nn + j] * c_n[j];
            F_null[i] = s + f_hat[c->axes[i]];
        }
    } else {
        for (long i = 0; i < nn; i++) {
            double s = 0.0;
            for (long j = 0; j < nn; j++) s += Lam_n[i * nn + j] * (c->f_null[j] + c_n[j]);
            F_null[i] = s + f_hat[c->axes[i]];
        }
    }
    if (c->compensate) /* eq. (48): minus the rows of Lambda f_t */
        for (long i = 0; i < nn; i++) F_null[i] -= dot3(Lam + 3 * c->axes[i], f_t);
    /* tau = tau_0 + J_n^T F_null + J^T (Lambda (b - J M^-1 J_n^T F_null) + f_hat) */
    double cc[3], coef[KMAX];
    for (int i = 0; i < 3; i++) {
        double s = 0.0;
        for (long j = 0; j < nn; j++) s += G[i * nb + 3 + j] * F_null[j];
        cc[i] = b[i] - s;
    }
    for (int i = 0; i < 3; i++) coef[i] = f_hat[i] + dot3(Lam + 3 * i, cc);
    for (long i = 0; i < nn; i++) coef[3 + i] = F_null[i];
    for (long j = 0; j < n; j++) {
        double s = 0.0;
        for (long i = 0; i < k; i++) s += c->A[i * n + j] * coef[i];
        c->tau[j] = s + c->tau0[j];
    }
}

void ops_step(ops_ctx *c) {
    ops_begin(c);
    ops_end(c);
}
