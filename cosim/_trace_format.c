/* The MCAP Message records of a block of recorded steps, for cosim/trace.py's StepRecorder.
 *
 * Python hands over the block's values (m steps of n float64, step-major), the
 * shortest round-trip text of every value (orjson's, or repr's: one "[t,t,...]"
 * text), the integer columns as int64, and each channel's message template cut at
 * its placeholders. For every step and channel this writes the Message record
 * (MCAP spec, "Message": opcode 0x05, record length u64, channel id u16,
 * sequence u32, log time u64, publish time u64, then the data), its data being
 * the template's pieces with each value's text between them: a float as repr
 * writes it (the token's digits, in repr's notation: an exponent always signed
 * and of two digits at least, 1e-5 <= |v| < 1e-4 with an exponent; nan, inf,
 * -inf), an integer in decimal, a boolean as true or false. No digit is
 * computed here: the digits are the token's.
 */

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the token scan reads 8 bytes as a little-endian word"
#endif

enum { KIND_FLOAT = 0, KIND_INT = 1, KIND_BOOL = 2 };

static char *put_le(char *p, uint64_t v, int bytes) {
    for (int i = 0; i < bytes; i++)
        p[i] = (char)(v >> (8 * i));
    return p + bytes;
}

/* The shortest round-trip text of a finite double, copied to start..end, rewritten in place in
   repr's notation (its digits kept); returns its new end. */
static char *to_repr_notation(char *start, char *end, double v) {
    char *e = NULL;
    for (char *q = end - 1; q >= start && q >= end - 5; q--)   /* an exponent is at most "e-324" */
        if (*q == 'e') {
            e = q;
            break;
        }
    if (e != NULL) {                            /* 3.2e-7 -> 3.2e-07, 1e16 -> 1e+16 */
        char *digits = e + 1;
        char sign = '+';
        if (*digits == '-' || *digits == '+')
            sign = *digits++;
        long n = (long)(end - digits);
        char exponent[4];
        memcpy(exponent, digits, (size_t)n);
        char *p = e + 1;
        *p++ = sign;
        if (n == 1)
            *p++ = '0';
        memcpy(p, exponent, (size_t)n);
        return p + n;
    }
    double a = fabs(v);                         /* 0.000025 -> 2.5e-05 (repr's exponent from 1e-4 down) */
    if (a >= 1e-5 && a < 1e-4) {
        char *t = start + (*start == '-');
        if (end - t > 6 && memcmp(t, "0.0000", 6) == 0) {
            long rest = (long)(end - t) - 7;    /* the digits after the first */
            t[0] = t[6];
            char *p = t + 1;
            if (rest > 0) {
                *p++ = '.';
                memmove(p, t + 7, (size_t)rest);
                p += rest;
            }
            memcpy(p, "e-05", 4);
            return p + 4;
        }
    }
    return end;
}

static char *put_int(char *p, int64_t v) {
    char digits[24];
    int n = 0;
    uint64_t u = v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v;
    do {
        digits[n++] = (char)('0' + u % 10);
        u /= 10;
    } while (u);
    if (v < 0)
        *p++ = '-';
    while (n)
        *p++ = digits[--n];
    return p;
}

/* Returns the bytes written to out, -1 if out is too small, -2 if the tokens do not match the values. */
long cosim_format_records(const double *values, long m, long n, const char *tokens, long tokens_len,
                          const int64_t *ints, long n_int, const signed char *kinds,
                          const int64_t *channel_values, const int64_t *channel_ids, long n_channels,
                          const char *glue, const int64_t *glue_at, const int64_t *log_times,
                          const int64_t *publish_times, char *out, long capacity, int64_t *lengths) {
    const char *tok = tokens, *tokens_end = tokens + tokens_len;
    char *p = out, *end = out + capacity;
    if (tokens_len < 2 || tokens[0] != '[' || tokens[tokens_len - 1] != ']')
        return -2;                              /* the closing ']' ends every scan */
    tok++;
    for (long r = 0; r < m; r++) {
        const double *row = values + r * n;
        const int64_t *int_row = ints + r * n_int;
        long col = 0, piece = 0, int_col = 0;
        for (long c = 0; c < n_channels; c++) {
            long nv = (long)channel_values[c];
            if (end - p < 31 + nv * 26 + (glue_at[piece + nv + 1] - glue_at[piece]))
                return -1;
            char *head = p, *data = p + 31;
            p = data;
            for (long i = 0; i <= nv; i++) {
                long g = (long)(glue_at[piece + 1] - glue_at[piece]);
                if (g == 1)
                    *p++ = glue[glue_at[piece]];
                else {
                    memcpy(p, glue + glue_at[piece], (size_t)g);
                    p += g;
                }
                piece++;
                if (i == nv)
                    break;
                /* the value's token, copied as it is scanned: it ends at ',' or at the closing ']' */
                if (tok >= tokens_end)
                    return -2;
                char *start = p;
                if (tokens_end - tok >= 32) {   /* 8 bytes at a time: copy 24, find the ',' or ']' in 32 */
                    long len = -1;
                    for (int w = 0; w < 4 && len < 0; w++) {
                        uint64_t word;
                        memcpy(&word, tok + 8 * w, 8);
                        if (w < 3)
                            memcpy(p + 8 * w, &word, 8);
                        uint64_t a = word ^ 0x2C2C2C2C2C2C2C2Cull, b = word ^ 0x5D5D5D5D5D5D5D5Dull;
                        uint64_t hit = ((a - 0x0101010101010101ull) & ~a) | ((b - 0x0101010101010101ull) & ~b);
                        hit &= 0x8080808080808080ull;
                        if (hit)
                            len = 8 * w + __builtin_ctzll(hit) / 8;
                    }
                    if (len < 0 || len > 24)
                        return -2;              /* no shortest text of a double is longer than 24 */
                    p += len;
                    tok += len + 1;
                } else {
                    char ch;
                    const char *limit = tok + 25;
                    while ((ch = *tok) != ',' && ch != ']' && tok < limit) {
                        *p++ = ch;
                        tok++;
                    }
                    if (tok == limit)
                        return -2;
                    tok++;
                }
                double v = row[col];
                switch (kinds[col]) {
                case KIND_INT:
                    p = put_int(start, int_row[int_col++]);
                    break;
                case KIND_BOOL:
                    memcpy(start, v != 0 ? "true" : "false", v != 0 ? 4 : 5);
                    p = start + (v != 0 ? 4 : 5);
                    break;
                default:
                    if (isnan(v)) {
                        memcpy(start, "nan", 3);
                        p = start + 3;
                    } else if (isinf(v)) {
                        memcpy(start, v > 0 ? "inf" : "-inf", v > 0 ? 3 : 4);
                        p = start + (v > 0 ? 3 : 4);
                    } else {
                        p = to_repr_notation(start, p, v);
                    }
                }
                col++;
            }
            int64_t size = (int64_t)(p - data);
            lengths[r * n_channels + c] = size;
            char *h = head;
            *h++ = 0x05;
            h = put_le(h, (uint64_t)size + 22, 8);
            h = put_le(h, (uint64_t)channel_ids[c], 2);
            h = put_le(h, 0, 4);
            h = put_le(h, (uint64_t)log_times[r], 8);
            put_le(h, (uint64_t)publish_times[r], 8);
        }
        if (col != n)
            return -2;
    }
    return (long)(p - out);
}

/* zlib's crc32 (passed in: the address of libz's own, which is faster than a table here) of
   each of n buffers: the chunks' uncompressed_crc (MCAP spec, "Chunk"), for many chunks in one
   call, so that the writer's thread takes the GIL back once for all of them. */
typedef unsigned long (*crc32_function)(unsigned long crc, const unsigned char *buf, unsigned int len);

void cosim_crc32_many(void *crc32, const unsigned char *const *buffers, const int64_t *sizes, long n,
                      uint32_t *crcs) {
    crc32_function f = (crc32_function)crc32;
    for (long i = 0; i < n; i++)
        crcs[i] = (uint32_t)f(0, buffers[i], (unsigned int)sizes[i]);
}

/* The Message Index records of a chunk's n messages (MCAP spec, "Message Index": opcode 0x07,
   record length u64, channel id u16, entries' bytes u32, then (log time u64, offset u64) per
   message): one record per channel, by ascending channel id, each listing its messages in the
   order given. messages holds (channel id, log time, offset) per message. Writes the records to
   out (at most 31 n bytes), each record's channel id and size to channel_ids and sizes, the
   messages' log time span to span; returns the number of records. */
long cosim_message_indexes(const int64_t *messages, long n, char *out, int64_t *channel_ids, int64_t *sizes,
                           int64_t *span) {
    long records = 0;
    int64_t previous = -1;
    char *p = out;
    span[0] = n ? messages[1] : 0;
    span[1] = n ? messages[1] : 0;
    for (long i = 0; i < n; i++) {
        if (messages[3 * i + 1] < span[0])
            span[0] = messages[3 * i + 1];
        if (messages[3 * i + 1] > span[1])
            span[1] = messages[3 * i + 1];
    }
    for (;;) {
        int64_t id = -1;                        /* the smallest channel id above the previous one */
        for (long i = 0; i < n; i++)
            if (messages[3 * i] > previous && (id < 0 || messages[3 * i] < id))
                id = messages[3 * i];
        if (id < 0)
            return records;
        char *record = p;
        p += 15;
        for (long i = 0; i < n; i++)
            if (messages[3 * i] == id) {
                p = put_le(p, (uint64_t)messages[3 * i + 1], 8);
                p = put_le(p, (uint64_t)messages[3 * i + 2], 8);
            }
        uint64_t entries = (uint64_t)(p - record - 15);
        char *h = record;
        *h++ = 0x07;
        h = put_le(h, entries + 6, 8);
        h = put_le(h, (uint64_t)id, 2);
        put_le(h, entries, 4);
        channel_ids[records] = id;
        sizes[records] = (int64_t)(p - record);
        records++;
        previous = id;
    }
}
