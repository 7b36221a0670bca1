/* One step of the AOB Kalman recursion for one axis (seed 000 eq. 34-36, seed 001 eq. 35-37),
 * controllers.aob.riccati_step's operations in plain loops, compiled by
 * cosim.native.compiled_library and called through ctypes by controllers.aob.AOB for an axis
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
