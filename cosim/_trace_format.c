/* The MCAP records cosim/trace.py's TraceWriter builds in C: the CRCs of many chunks in one
 * call, and the Message Index records of a chunk. (The messages themselves are CDR, built
 * with numpy: cosim/trace.py's _CdrRecords.)
 */

#include <stddef.h>
#include <stdint.h>
#include <string.h>

static char *put_le(char *p, uint64_t v, int bytes) {
    for (int i = 0; i < bytes; i++)
        p[i] = (char)(v >> (8 * i));
    return p + bytes;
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
