/* The AOB's arithmetic in C, compiled by cosim.native.compiled_library and called through ctypes
 * by controllers.aob.AOB: `aob_step`, the step of every axis (seed 000 eq. 28-32, 30, seed 001
 * eq. 40), and `aob_riccati_step`, one step of the Kalman recursion for one axis.
 *
 * aob_step: pred = Wp [x_hat; u_prev] (eq. 28/31), x_hat = pred + K_k (y - C pred) (eq. 32), then
 * [u, a, F] = Wo [x_hat; u_prev; f_d; v] (eq. 30, 40) and u_prev = u, with AOB._build_maps's Wp and
 * Wo (row-major) and the state Z = [x_hat (axis after axis) | u_prev | f_d | v]. The products sum in
 * index order, numpy's matmul in BLAS's: equal to rounding (tests/test_controller_fast_paths.py).
 *
 * aob_riccati_step: controllers.aob.riccati_step's operations in plain loops, for an axis
 * whose Phi_n was adapted (eq. 61), the only recursion the AOB runs in its step.
 *
 * P1 = Phi P Phi^T + Q, K = P1 C^T / (C P1 C^T + R), P = P1 - K (C P1); P is overwritten.
 * Returns 1 when the new P equals the old one (==, as numpy.array_equal: the recursion has settled),
 * 0 if not, -1 if m is out of range.
 * Matrices are row-major m x m, m <= MMAX. The sums run in index order: the result agrees with
 * riccati_step's (numpy, BLAS) to rounding, tests/test_controller_fast_paths.py and
 * tests/test_aob.py.
 */
#define MMAX 16

long aob_riccati_step(long m, double *P, const double *Phi, const double *C, const double *Q, double R,
                      double *K) {
    double T[MMAX * MMAX], P1[MMAX * MMAX], P1C[MMAX], CP1[MMAX];
    if (m < 1 || m > MMAX) return -1;
    for (long i = 0; i < m; i++) /* T = Phi P */
        for (long j = 0; j < m; j++) {
            double s = 0.0;
            for (long l = 0; l < m; l++) s += Phi[i * m + l] * P[l * m + j];
            T[i * m + j] = s;
        }
    for (long i = 0; i < m; i++) /* P1 = T Phi^T + Q */
        for (long j = 0; j < m; j++) {
            double s = 0.0;
            for (long l = 0; l < m; l++) s += T[i * m + l] * Phi[j * m + l];
            P1[i * m + j] = s + Q[i * m + j];
        }
    double den = 0.0;
    for (long i = 0; i < m; i++) {
        double s = 0.0, t = 0.0;
        for (long l = 0; l < m; l++) s += P1[i * m + l] * C[l], t += C[l] * P1[l * m + i];
        P1C[i] = s, CP1[i] = t;
    }
    for (long l = 0; l < m; l++) den += P1C[l] * C[l];
    den += R;
    for (long i = 0; i < m; i++) K[i] = P1C[i] / den;
    long settled = 1;
    for (long i = 0; i < m; i++)
        for (long j = 0; j < m; j++) {
            double p = P1[i * m + j] - K[i] * CP1[j];
            if (p != P[i * m + j]) settled = 0; /* numpy.array_equal's test: nan never equal */
            P[i * m + j] = p;
        }
    return settled;
}

typedef struct {
    long n, m;           /* axes, states per axis */
    const double *Wp;    /* n m x (n m + n) */
    const double *Wo;    /* 3 n x (n m + 3 n) */
    double *Z;           /* n m + 3 n: x_hat, u_prev, f_d, v */
    const double *y;     /* n: the measurement */
    double *pred;        /* n m */
    double *O;           /* 3 n: u, a, F */
} aob_ctx;

long aob_ctx_size(void) { return (long)sizeof(aob_ctx); }

void aob_step(const aob_ctx *c, const double *K) {
    const long n = c->n, m = c->m, nm = n * m, cp = nm + n, co = nm + 3 * n;
    double *Z = c->Z, *pred = c->pred, *O = c->O;
    for (long r = 0; r < nm; r++) {
        const double *w = c->Wp + r * cp;
        double s = 0.0;
        for (long j = 0; j < cp; j++) s += w[j] * Z[j];
        pred[r] = s;
    }
    for (long i = 0; i < n; i++) {
        const double e = c->y[i] - pred[i * m];
        for (long r = i * m; r < (i + 1) * m; r++) Z[r] = K[r] * e + pred[r];
    }
    for (long r = 0; r < 3 * n; r++) {
        const double *w = c->Wo + r * co;
        double s = 0.0;
        for (long j = 0; j < co; j++) s += w[j] * Z[j];
        O[r] = s;
    }
    for (long i = 0; i < n; i++) Z[nm + i] = O[i];
}
