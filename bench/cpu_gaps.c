/* How long this machine takes the CPU away from a running program.
 *
 * Spins for 10 s reading CLOCK_MONOTONIC and counts the gaps between two reads longer
 * than 1 ms and 10 ms: time the (virtual) CPU was not running this thread, although it
 * never sleeps or makes a system call. On a machine fit for a 1 kHz realtime loop there
 * are none; bench/realtime_jitter.py cannot do better than this floor.
 *
 *     gcc -O2 -o /tmp/cpu_gaps bench/cpu_gaps.c && /tmp/cpu_gaps
 */
#include <stdio.h>
#include <time.h>

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

int main(void)
{
    double t0 = now(), prev = t0, worst = 0.0;
    int over_1ms = 0, over_10ms = 0;
    while (prev - t0 < 10.0) {
        double t = now(), gap = t - prev;
        over_1ms += gap > 1e-3;
        over_10ms += gap > 10e-3;
        if (gap > worst)
            worst = gap;
        prev = t;
    }
    printf("10 s spinning: gaps > 1 ms: %d, > 10 ms: %d, worst %.1f ms\n", over_1ms, over_10ms, worst * 1e3);
    return 0;
}
