/* _links.c: the constant-delay links of cosim's step loop, in C (cosim/links.py, LinkBank).
 *
 * A link whose every sample arrives a fixed d >= 1 steps after it was sent, with
 * no loss, noise or jitter, is a ring of d + 1 rows: push writes the sender's Y
 * slots into the row of step k + d, release copies the row of step k (with its
 * recorded delivery fields) into the receiver's Y slots. This is cosim.links.Link's
 * constant path, the same copies in the same order, for all such links of a
 * process in two calls a step instead of two Python calls per link. Because
 * d >= 1, the row a step releases is never the row it pushes, so every release
 * of step k can run before any push of step k (LinkBank's docstring).
 *
 * Each link is one row of an int64 table (LinkBank.FIELDS gives the columns):
 * addresses of its ring, first sample, receiver slots, sender slot indices and
 * per-row bookkeeping, its sizes, and its state, which Python reads back.
 */
#include <stdint.h>

enum {
    LK_RING, LK_FIRST, LK_OUT, LK_SRC, LK_RING_STEP, LK_RING_SEQ, LK_RING_TSEND,
    LK_ROW, LK_WIDTH, LK_CAP, LK_DELAY, LK_PERIOD, LK_RECORD, LK_H_NS,
    LK_SEQ, LK_FILLED, LK_LAST_PUSH, LK_LAST_RELEASE, LK_RELEASED_SEQ, LK_RELEASED_TSEND,
    LK_N_FIELDS
};

long cosim_links_fields(void) { return LK_N_FIELDS; }

/* Every link whose sender runs at step k (k a multiple of its period) sends Y[src]. */
void cosim_links_push(int64_t *table, long n, const double *Y, long k)
{
    for (long i = 0; i < n; i++) {
        int64_t *L = table + i * LK_N_FIELDS;
        if (k % L[LK_PERIOD])
            continue;
        const int64_t *src = (const int64_t *)(intptr_t)L[LK_SRC];
        const int64_t width = L[LK_WIDTH];
        const int64_t seq = L[LK_SEQ]++;
        if (seq == 0) {
            double *first = (double *)(intptr_t)L[LK_FIRST];
            for (int64_t j = 0; j < width; j++)
                first[j] = Y[src[j]];
        }
        const int64_t arrival = k + L[LK_DELAY];
        const int64_t slot = arrival % L[LK_CAP];
        double *row = (double *)(intptr_t)L[LK_RING] + slot * L[LK_ROW];
        for (int64_t j = 0; j < width; j++)
            row[j] = Y[src[j]];
        if (L[LK_RECORD])
            row[L[LK_ROW] - 1] = (double)k;
        ((int64_t *)(intptr_t)L[LK_RING_STEP])[slot] = arrival;
        ((int64_t *)(intptr_t)L[LK_RING_SEQ])[slot] = seq;
        ((int64_t *)(intptr_t)L[LK_RING_TSEND])[slot] = k * L[LK_H_NS];
        L[LK_LAST_PUSH] = k;
    }
}

/* Every link delivers the row due at step k, or its first sample once, as Link.release does. */
void cosim_links_release(int64_t *table, long n, long k)
{
    for (long i = 0; i < n; i++) {
        int64_t *L = table + i * LK_N_FIELDS;
        const int64_t slot = k % L[LK_CAP];
        const double *from = 0;
        L[LK_LAST_RELEASE] = k;
        if (((const int64_t *)(intptr_t)L[LK_RING_STEP])[slot] == k) {
            from = (const double *)(intptr_t)L[LK_RING] + slot * L[LK_ROW];
            L[LK_RELEASED_SEQ] = ((const int64_t *)(intptr_t)L[LK_RING_SEQ])[slot];
            L[LK_RELEASED_TSEND] = ((const int64_t *)(intptr_t)L[LK_RING_TSEND])[slot];
        } else if (!L[LK_FILLED] && L[LK_SEQ] > 0) {
            from = (const double *)(intptr_t)L[LK_FIRST];
        } else {
            continue;
        }
        L[LK_FILLED] = 1;
        double *out = (double *)(intptr_t)L[LK_OUT];
        for (int64_t j = 0; j < L[LK_ROW]; j++)
            out[j] = from[j];
    }
}
