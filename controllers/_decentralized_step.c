/* controllers.decentralized.Decentralized's step (seed 004 eq. 15-19) with its own serial-chain
 * kinematics and dynamics, compiled by cosim.native.checked_library and called through ctypes.
 *
 * The step is the straightforward one of tests/reference_controllers.py's RefDecentralized, in
 * the same order: the nominal state at t (Newton on joints 1-3 towards the tool line, the
 * velocity and acceleration from the arm Jacobian and the frame's classical acceleration; the
 * last step's look-ahead when t is the float the last step looked ahead to) and at t + dt,
 * the nominal pressures p0 = (M a + B v + P(q, v, a; theta)) / disp of both under the
 * estimated payload (the look-ahead's at t when theta has not moved), eq. (15)'s
 * u = N(u0 - D_i(theta) dx_i) with the gains interpolated on the payload grid, and eq.
 * (18)-(19)'s estimator with the sensitivity S = dP/dm_p (eq. 17) and the payload-free
 * torques at the measured state and the nominal acceleration.
 *
 * What pinocchio computes for the reference is computed here in world coordinates:
 * placements o_i, R_i, joint axes z_i, angular velocity and acceleration, the origins'
 * velocity and classical acceleration (Craig's outward recursion), then the Newton-Euler
 * inward recursion of forces and moments about each joint origin (RNEA); a point-mass payload
 * adds m_p (a_p - g) at its point of the last body, and S is the same term for m_p = 1 (the
 * torques are linear in m_p: what the reference gets from the joint torque regressor).
 * The placements and the arm Jacobian are pinocchio's operations in pinocchio's order
 * (forwardKinematics' oMi = oMparent (placement M_joint(q)) for revolute and prismatic joints,
 * computeFrameJacobian's (o_i - o_tool) x z columns), and the 3 x 3 systems are solved by
 * the dgesv numpy.linalg.solve calls (its address in dec_ctx.dgesv), so Newton's nominal
 * q and the nominal rates come out bit for bit the reference's; the accelerations, the RNEA
 * and S are in another order than pinocchio's spatial algebra (a few ulp), and the closed
 * loop is within the same-results bar of docs/architecture.md (bench/same_results.py on
 * seed004's scenarios). tests/test_controller_fast_paths.py holds the step to the reference
 * within 1e-12 of each output's largest value. Matrices are row-major 3 x 3.
 */
#include <math.h>
#include <string.h>

#define NMAX 8  /* joints */
#define GMAX 16 /* payloads of the gain schedule */

/* LAPACK's dgesv, ILP64 (numpy's own OpenBLAS: the routine numpy.linalg.solve calls) */
typedef void (*dgesv_fn)(const long long *n, const long long *nrhs, double *a, const long long *lda,
                         long long *ipiv, double *b, const long long *ldb, long long *info);

typedef struct {
    dgesv_fn dgesv;                /* NULL: the elimination of solve3 instead */
    /* the mechanism (set in reset) */
    long n;
    long prismatic[NMAX];          /* 1: prismatic along axis, 0: revolute about it */
    double axis[NMAX * 3];         /* unit axis in the joint's frame */
    double place_R[NMAX * 9];      /* joint placement in the parent's frame */
    double place_p[NMAX * 3];
    double mass[NMAX];             /* body inertias, payload-free: mass, kg */
    double com[NMAX * 3];          /* centre of mass in the joint's frame, m */
    double Ic[NMAX * 9];           /* rotational inertia about the centre of mass, joint's axes */
    double tool_R[9], tool_p[3];   /* the tool frame in the last joint's frame */
    double gravity[3];             /* m/s^2, world */
    double payload_com[3];         /* payload point in the last joint's frame */
    /* the nominal line and the actuators (eq. 1) */
    double A[3], d[3], T, dt;
    double c[NMAX], disp[NMAX], M[NMAX], B[NMAX], K_ce[NMAX], K_q[NMAX], u_max[NMAX];
    /* gains and estimator */
    long adaptive, ngrid;
    double grid[GMAX], gains[GMAX * NMAX * 3], fixed_gains[NMAX * 3];
    double est_gain, est_eps, lo, hi;
    /* state kept between steps */
    double theta;
    double q_ik[NMAX];             /* Newton's warm start */
    long have_ahead;
    double t_ahead, theta_ahead;
    double q_ahead[NMAX], v_ahead[NMAX], a_ahead[NMAX], p_ahead[NMAX];
    /* the step's inputs and outputs */
    double q[NMAX], dq[NMAX], p[NMAX], P[NMAX];
    double u[NMAX], q_nom[NMAX];
    double target[3];              /* the tool point Newton could not reach (dec_step returned 1) */
} dec_ctx;

long dec_ctx_size(void) { return (long)sizeof(dec_ctx); }

/* ---- small 3-vector and 3 x 3 algebra ------------------------------------------------ */

static void cross(const double a[3], const double b[3], double o[3]) {
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    o[0] = x, o[1] = y, o[2] = z;
}

static double dot(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void mat_vec(const double R[9], const double x[3], double o[3]) {
    double a = R[0] * x[0] + R[1] * x[1] + R[2] * x[2], b = R[3] * x[0] + R[4] * x[1] + R[5] * x[2];
    o[2] = R[6] * x[0] + R[7] * x[1] + R[8] * x[2];
    o[0] = a, o[1] = b;
}

static void mat_mul(const double X[9], const double Y[9], double o[9]) {
    double t[9];
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 3; k++) t[3 * r + k] = X[3 * r] * Y[k] + X[3 * r + 1] * Y[3 + k] + X[3 * r + 2] * Y[6 + k];
    memcpy(o, t, sizeof t);
}

/* x with J x = b for a 3 x 3 J: numpy.linalg.solve's dgesv when c->dgesv is set (the same
 * routine on the same numbers, so the same bits), else Gaussian elimination with partial pivoting
 * (another order of operations). */
static void solve3(const dec_ctx *c, const double J[9], const double b[3], double x[3]) {
    if (c->dgesv) {
        const long long n = 3, nrhs = 1;
        long long ipiv[3], info;
        double a[9];
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < 3; k++) a[3 * k + r] = J[3 * r + k];  /* column-major */
        x[0] = b[0], x[1] = b[1], x[2] = b[2];
        c->dgesv(&n, &nrhs, a, &n, ipiv, x, &n, &info);
        return;
    }
    double a[3][4];
    for (int r = 0; r < 3; r++) {
        for (int k = 0; k < 3; k++) a[r][k] = J[3 * r + k];
        a[r][3] = b[r];
    }
    for (int col = 0; col < 3; col++) {
        int piv = col;
        for (int r = col + 1; r < 3; r++)
            if (fabs(a[r][col]) > fabs(a[piv][col])) piv = r;
        if (piv != col)
            for (int k = 0; k < 4; k++) {
                double t = a[col][k];
                a[col][k] = a[piv][k], a[piv][k] = t;
            }
        for (int r = col + 1; r < 3; r++) {
            double l = a[r][col] / a[col][col];
            for (int k = col; k < 4; k++) a[r][k] -= l * a[col][k];
        }
    }
    for (int r = 2; r >= 0; r--) {
        double s = a[r][3];
        for (int k = r + 1; k < 3; k++) s -= a[r][k] * x[k];
        x[r] = s / a[r][r];
    }
}

/* ---- kinematics ----------------------------------------------------------------------- */

typedef struct {
    double o[NMAX + 1][3], R[NMAX][9], z[NMAX][3];  /* o[n]: the tool point */
    double r[NMAX + 1][3];                          /* o[i] - o[i-1] (o[-1]: the world's origin), made
                                                       from the placements, not by subtracting the o */
    double w[NMAX][3], al[NMAX][3];                 /* angular velocity and acceleration */
    double v[NMAX + 1][3], a[NMAX + 1][3];          /* origins' velocity and classical acceleration */
} chain;

/* Placements of every joint frame and the tool point at q. */
static void placements(const dec_ctx *c, const double *q, chain *k) {
    static const double I3[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    static const double zero[3] = {0, 0, 0};
    const double *Rp = I3, *op = zero;
    for (int i = 0; i < c->n; i++) {
        double R[9], off[3];
        const double *ax = c->axis + 3 * i;
        mat_mul(Rp, c->place_R + 9 * i, R);
        mat_vec(Rp, c->place_p + 3 * i, off);
        mat_vec(R, ax, k->z[i]);
        if (c->prismatic[i]) {  /* pinocchio's order: R_parent (place_p + place_R axis q) */
            double lp[3], la[3] = {ax[0] * q[i], ax[1] * q[i], ax[2] * q[i]}, pa[3];
            mat_vec(c->place_R + 9 * i, la, pa);
            for (int j = 0; j < 3; j++) lp[j] = c->place_p[3 * i + j] + pa[j];
            memcpy(k->R[i], R, sizeof R);
            mat_vec(Rp, lp, k->r[i]);
        } else {  /* R_i = R Rot(axis, q_i), Rodrigues */
            double s = sin(q[i]), co = cos(q[i]), v = 1.0 - co, x = ax[0], y = ax[1], zz = ax[2];
            /* about a coordinate axis the axis' own diagonal entry is exactly 1 (co + v can round) */
            double E[9] = {x == 1.0 ? 1.0 : co + x * x * v, x * y * v - zz * s, x * zz * v + y * s,
                           y * x * v + zz * s, y == 1.0 ? 1.0 : co + y * y * v, y * zz * v - x * s,
                           zz * x * v - y * s, zz * y * v + x * s, zz == 1.0 ? 1.0 : co + zz * zz * v};
            mat_mul(R, E, k->R[i]);
            memcpy(k->r[i], off, sizeof off);
        }
        for (int j = 0; j < 3; j++) k->o[i][j] = op[j] + k->r[i][j];
        Rp = k->R[i];
        op = k->o[i];
    }
    mat_vec(k->R[c->n - 1], c->tool_p, k->r[c->n]);
    for (int j = 0; j < 3; j++) k->o[c->n][j] = k->o[c->n - 1][j] + k->r[c->n][j];
}

/* Angular velocities and accelerations, and the origins' (and the tool point's) velocities and
 * classical accelerations, at (qd, qdd) on the placements of k; gravity not included. */
static void motion(const dec_ctx *c, const double *qd, const double *qdd, chain *k) {
    double w[3] = {0, 0, 0}, al[3] = {0, 0, 0}, v[3] = {0, 0, 0}, a[3] = {0, 0, 0};
    for (int i = 0; i <= c->n; i++) {
        double t[3], u[3];
        const double *r = k->r[i];
        /* origin i as a point of the parent body */
        cross(w, r, t);
        cross(al, r, u);
        double wr[3];
        cross(w, t, wr);
        for (int j = 0; j < 3; j++) v[j] += t[j], a[j] += u[j] + wr[j];
        if (i < c->n) {
            const double *z = k->z[i];
            double wz[3];
            cross(w, z, wz);
            if (c->prismatic[i]) {
                for (int j = 0; j < 3; j++) v[j] += z[j] * qd[i], a[j] += 2.0 * wz[j] * qd[i] + z[j] * qdd[i];
            } else {
                for (int j = 0; j < 3; j++) al[j] += wz[j] * qd[i] + z[j] * qdd[i], w[j] += z[j] * qd[i];
            }
            memcpy(k->w[i], w, sizeof w);
            memcpy(k->al[i], al, sizeof al);
        }
        memcpy(k->v[i], v, sizeof v);
        memcpy(k->a[i], a, sizeof a);
    }
}

/* Classical acceleration of a point of body b at offset r (world) from its origin. */
static void point_acc(const chain *k, int b, const double r[3], double out[3]) {
    double t[3], u[3], wr[3];
    cross(k->w[b], r, t);
    cross(k->w[b], t, wr);
    cross(k->al[b], r, u);
    for (int j = 0; j < 3; j++) out[j] = k->a[b][j] + u[j] + wr[j];
}

/* Joint torques of the Newton-Euler recursion (RNEA) on the motion in k, with a point mass m_p at
 * the payload point; with S, also S = dtau/dm_p (eq. 17). */
static void rnea(const dec_ctx *c, const chain *k, double m_p, double *tau, double *S) {
    const int n = (int)c->n, last = n - 1;
    double f[3] = {0, 0, 0}, mo[3] = {0, 0, 0};   /* force and moment on body i+1 by its parent side */
    double mS[3];                                  /* the unit payload's moment about o_i */
    double Fp[3], rp[3], ap[3];                    /* the unit payload's force and its point */
    mat_vec(k->R[last], c->payload_com, rp);
    point_acc(k, last, rp, ap);
    for (int j = 0; j < 3; j++) Fp[j] = ap[j] - c->gravity[j];
    for (int i = last; i >= 0; i--) {
        double rc[3], ac[3], F[3], Iw[9], RI[9], Rt[9], t[3], N[3], h[3];
        const double *R = k->R[i];
        mat_vec(R, c->com + 3 * i, rc);
        point_acc(k, i, rc, ac);
        for (int j = 0; j < 3; j++) F[j] = c->mass[i] * (ac[j] - c->gravity[j]);
        for (int r = 0; r < 3; r++)
            for (int s = 0; s < 3; s++) Rt[3 * r + s] = R[3 * s + r];
        mat_mul(R, c->Ic + 9 * i, RI);
        mat_mul(RI, Rt, Iw);
        mat_vec(Iw, k->al[i], N);
        mat_vec(Iw, k->w[i], h);
        cross(k->w[i], h, t);
        for (int j = 0; j < 3; j++) N[j] += t[j];
        /* moment about o_i: the child's, moved from o_{i+1}; the body's own */
        double m1[3], m2[3];
        cross(k->r[i + 1], f, m1);  /* r[n] (the tool's offset) at i = last, with f = 0 */
        cross(rc, F, m2);
        for (int j = 0; j < 3; j++) mo[j] += m1[j] + m2[j] + N[j], f[j] += F[j];
        if (i == last) {
            double Fm[3], m3[3];
            for (int j = 0; j < 3; j++) Fm[j] = m_p * Fp[j];
            cross(rp, Fm, m3);
            for (int j = 0; j < 3; j++) mo[j] += m3[j], f[j] += Fm[j];
        }
        tau[i] = c->prismatic[i] ? dot(k->z[i], f) : dot(k->z[i], mo);
        if (S) {
            if (i == last) {
                cross(rp, Fp, mS);
            } else {
                double m4[3];
                cross(k->r[i + 1], Fp, m4);
                for (int j = 0; j < 3; j++) mS[j] += m4[j];
            }
            S[i] = c->prismatic[i] ? dot(k->z[i], Fp) : dot(k->z[i], mS);
        }
    }
}

/* ---- the nominal trajectory ------------------------------------------------------------- */

/* s, s', s'' of the triangular velocity profile at t (controllers.decentralized.triangular_profile). */
static void profile(double t, double T, double s[3]) {
    if (t <= 0.0) { s[0] = s[1] = s[2] = 0.0; return; }
    if (t >= T) { s[0] = 1.0, s[1] = s[2] = 0.0; return; }
    double a = 4.0 / (T * T);
    if (t <= T / 2) { s[0] = 0.5 * a * (t * t), s[1] = a * t, s[2] = a; return; }
    double tr = T - t;
    s[0] = 1.0 - 0.5 * a * (tr * tr), s[1] = a * tr, s[2] = -a;
}

/* The arm Jacobian: the tool point's linear velocity per rate of joints 1-3, world (3 x 3). */
static void arm_jacobian(const dec_ctx *c, const chain *k, double J[9]) {
    for (int i = 0; i < 3; i++) {
        double col[3];
        if (c->prismatic[i]) {
            memcpy(col, k->z[i], sizeof col);
        } else {  /* pinocchio's order: (o_i - o_tool) x z */
            double a[3];
            for (int j = 0; j < 3; j++) a[j] = k->o[i][j] - k->o[c->n][j];
            cross(a, k->z[i], col);
        }
        for (int j = 0; j < 3; j++) J[3 * j + i] = col[j];
    }
}

/* Nominal q, v, a at time t from the warm start c->q_ik (Decentralized.nominal): 0, or 1 when
 * Newton did not bring the tool within 1e-6 m of its point (c->target). */
static int nominal(dec_ctx *c, double t, double *q, double *v, double *a) {
    const int n = (int)c->n;
    double s[3], target[3], J[9], err[3], dx[3], zero[NMAX] = {0};
    chain k;
    profile(t, c->T, s);
    for (int j = 0; j < 3; j++) target[j] = c->A[j] + s[0] * c->d[j];
    memcpy(q, c->q_ik, n * sizeof *q);
    int converged = 0;
    for (int it = 0; it < 10; it++) {
        placements(c, q, &k);
        for (int j = 0; j < 3; j++) err[j] = target[j] - k.o[n][j];
        if (sqrt(dot(err, err)) < 1e-10) { converged = 1; break; }
        arm_jacobian(c, &k, J);
        solve3(c, J, err, dx);
        for (int j = 0; j < 3; j++) q[j] += dx[j];
    }
    if (!converged) {
        placements(c, q, &k);
        for (int j = 0; j < 3; j++) err[j] = target[j] - k.o[n][j];
        if (!(sqrt(dot(err, err)) <= 1e-6)) { memcpy(c->target, target, sizeof target); return 1; }  /* nan too */
    }
    arm_jacobian(c, &k, J);
    double b[3];
    for (int j = 0; j < 3; j++) b[j] = s[1] * c->d[j];
    for (int i = 0; i < n; i++) v[i] = a[i] = 0.0;
    solve3(c, J, b, v);
    motion(c, v, zero, &k);  /* the tool's classical acceleration at qdd = 0: Jdot v */
    for (int j = 0; j < 3; j++) b[j] = s[2] * c->d[j] - k.a[n][j];
    solve3(c, J, b, a);
    return 0;
}

/* Load pressures that make eq. (1) follow (q, v, a) under the payload theta (Decentralized.nominal_pressure). */
static void nominal_pressure(const dec_ctx *c, const double *q, const double *v, const double *a, double theta,
                             double *p0) {
    chain k;
    double P0[NMAX];
    placements(c, q, &k);
    motion(c, v, a, &k);
    rnea(c, &k, theta, P0, NULL);
    for (int i = 0; i < c->n; i++) p0[i] = (c->M[i] * a[i] + c->B[i] * v[i] + P0[i]) / c->disp[i];
}

/* ---- the step ----------------------------------------------------------------------------- */

/* The gains at theta (GainSchedule.__call__): the grid's ends clamped, linear in between. */
static void gains_at(const dec_ctx *c, double theta, double *g) {
    const int n3 = 3 * (int)c->n, m = (int)c->ngrid;
    if (!c->adaptive) { memcpy(g, c->fixed_gains, n3 * sizeof *g); return; }
    if (theta <= c->grid[0]) { memcpy(g, c->gains, n3 * sizeof *g); return; }
    if (theta >= c->grid[m - 1]) { memcpy(g, c->gains + (m - 1) * NMAX * 3, n3 * sizeof *g); return; }
    int k = 0;
    while (c->grid[k + 1] < theta) k++;  /* numpy.searchsorted(grid, theta) - 1 */
    double w = (theta - c->grid[k]) / (c->grid[k + 1] - c->grid[k]);
    const double *g0 = c->gains + k * NMAX * 3, *g1 = g0 + NMAX * 3;
    for (int j = 0; j < n3; j++) g[j] = (1.0 - w) * g0[j] + w * g1[j];
}

/* One controller step at time t on c->q, dq, p, P: c->u, c->q_nom and c->theta. 0, or 1 when the
 * nominal tool point c->target is out of reach. */
int dec_step(dec_ctx *c, double t) {
    const int n = (int)c->n;
    double q0[NMAX], v0[NMAX], a0[NMAX], q1[NMAX], v1[NMAX], a1[NMAX], p0[NMAX], p1[NMAX], g[NMAX * 3];
    int ahead = c->have_ahead && c->t_ahead == t;
    if (ahead) {
        memcpy(q0, c->q_ahead, n * sizeof *q0);
        memcpy(v0, c->v_ahead, n * sizeof *v0);
        memcpy(a0, c->a_ahead, n * sizeof *a0);
    } else if (nominal(c, t, q0, v0, a0)) {
        return 1;
    }
    memcpy(c->q_ik, q0, n * sizeof *q0);
    double t1 = t + c->dt, theta = c->theta;
    if (nominal(c, t1, q1, v1, a1)) return 1;
    /* nominal programmed control u0 (eq. 15's u0_i) under the estimated payload */
    if (ahead && c->theta_ahead == theta)
        memcpy(p0, c->p_ahead, n * sizeof *p0);
    else
        nominal_pressure(c, q0, v0, a0, theta, p0);
    nominal_pressure(c, q1, v1, a1, theta, p1);
    c->have_ahead = 1, c->t_ahead = t1, c->theta_ahead = theta;
    memcpy(c->q_ahead, q1, n * sizeof *q1);
    memcpy(c->v_ahead, v1, n * sizeof *v1);
    memcpy(c->a_ahead, a1, n * sizeof *a1);
    memcpy(c->p_ahead, p1, n * sizeof *p1);
    gains_at(c, theta, g);
    for (int i = 0; i < n; i++) {
        double p0_dot = (p1[i] - p0[i]) / c->dt;
        double u0 = (p0_dot / c->c[i] + c->disp[i] * v0[i] + c->K_ce[i] * p0[i]) / c->K_q[i];
        const double *gi = g + 3 * i;
        double Ddx = gi[0] * (c->q[i] - q0[i]) + gi[1] * (c->dq[i] - v0[i]) + gi[2] * (c->p[i] - p0[i]);
        double u = u0 - Ddx;
        c->u[i] = u > c->u_max[i] ? c->u_max[i] : (u < -c->u_max[i] ? -c->u_max[i] : u);  /* eq. (15), N(u) */
    }
    memcpy(c->q_nom, q0, n * sizeof *q0);
    if (c->adaptive) {  /* eq. (18)-(19): model without payload, real state, nominal acceleration */
        chain k;
        double tau[NMAX], S[NMAX], res[NMAX], rr = 0.0, ss = 0.0, sr = 0.0;
        placements(c, c->q, &k);
        motion(c, c->dq, a0, &k);
        rnea(c, &k, 0.0, tau, S);
        for (int i = 0; i < n; i++) res[i] = (c->P[i] - tau[i]) - S[i] * theta;
        for (int i = 0; i < n; i++) rr += res[i] * res[i], ss += S[i] * S[i];
        if (!(sqrt(rr) < c->est_eps || ss == 0.0)) {
            for (int i = 0; i < n; i++) sr += S[i] * res[i];
            double th = theta + c->est_gain * sr / ss;
            c->theta = th < c->lo ? c->lo : (th > c->hi ? c->hi : th);
        }
    }
    return 0;
}
