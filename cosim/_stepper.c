/* _stepper.c: the plant phase of cosim's step loop, in C.
 *
 * One call gathers every plant's inputs from the run's signal vector Y, sets
 * them, calls doStep and writes the outputs back into Y, for all plants, in
 * Jacobi or Gauss-Seidel order, through the FMUs' own C functions. Python
 * keeps the FMI state machine, the controllers and the links; this file only
 * removes the per-call interpreter overhead of the hot path (issue 2, item 9).
 * cosim/stepper.py compiles it into the cache (against the FMI 2.0 and 3.0
 * headers fmpy ships) and describes the plants; at load it compares the sizes
 * of its ctypes structs with cosim_sizeof_plant and cosim_sizeof_step.
 *
 * The FMUs' functions are called through the standard's own prototypes
 * (fmi2FunctionTypes.h, fmi3FunctionTypes.h): fmi3DoStep takes and returns
 * fmi3Boolean, which is C's bool, not int (issue 12, item 4).
 */
#include <math.h>
#include <stddef.h>
#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"
#include "_crash.c"

_Static_assert(sizeof(fmi2ValueReference) == sizeof(fmi3ValueReference),
               "one value reference array serves FMI 2.0 and 3.0");

/* A group of one non-Float64 type of a plant (issue 15): its values are
 * converted between their C type and Y's double here, in the step call.
 * Integers up to +-2^53 are exact in Y; a 64-bit output beyond that is an
 * error (phase 6), an input is rounded half away from zero (llround: the
 * wiring allows a float source only with convert: round). */
enum { TYPE_FLOAT32 = 1, TYPE_INT8, TYPE_UINT8, TYPE_INT16, TYPE_UINT16, TYPE_INT32, TYPE_UINT32, TYPE_INT64,
       TYPE_UINT64, TYPE_BOOL3, TYPE_INTEGER2, TYPE_BOOLEAN2 };

typedef struct {
    void *fn;            /* fmi3Get<T>/fmi3Set<T>, fmi2GetInteger/fmi2SetBoolean ... */
    int type;            /* TYPE_* */
    int output;          /* 1: got into Y after the step; 0: set from Y before it */
    const fmi2ValueReference *vr;
    size_t n;
    const long *idx;     /* Y slot of each value */
    void *buf;           /* n values of the type (8 bytes reserved each) */
} Typed;

size_t cosim_sizeof_typed(void) { return sizeof(Typed); }

typedef struct {
    void *component;     /* fmi2Component or fmi3Instance */
    void *set_real;      /* fmi2SetReal or fmi3SetFloat64 */
    void *get_real;      /* fmi2GetReal or fmi3GetFloat64 */
    void *do_step;       /* fmi2DoStep or fmi3DoStep */
    int fmi3;            /* 0: FMI 2.0, 1: FMI 3.0 */
    const fmi2ValueReference *vr_in;
    size_t n_in;
    const long *in_idx;  /* Y index of each input */
    double *u;           /* input buffer, n_in */
    const fmi2ValueReference *vr_out;
    size_t n_out;
    double *y;           /* outputs, n_out: a slice of Y */
    int terminate;       /* FMI 3.0: terminateSimulation of the last doStep */
    int early;           /* FMI 3.0: earlyReturn of the last doStep (not allowed: an error) */
    long events;         /* FMI 3.0: doSteps that set eventHandlingNeeded (no event mode: reported) */
    Typed *typed;        /* the non-Float64 groups */
    size_t n_typed;
    long inexact;        /* phase 6: the value reference of a 64-bit output beyond +-2^53 */
} Plant;

size_t cosim_sizeof_plant(void) { return sizeof(Plant); }

/* Phases reported on failure: 1 set, 2 doStep, 3 get, 4 terminate requested, 5 early return,
 * 6 a 64-bit integer output beyond +-2^53. */

/* Y -> the typed input buffers. */
static void gather_typed(Plant *p, const double *Y) {
    for (size_t g = 0; g < p->n_typed; g++) {
        Typed *t = &p->typed[g];
        if (t->output) continue;
        for (size_t i = 0; i < t->n; i++) {
            double v = Y[t->idx[i]];
            switch (t->type) {
            case TYPE_FLOAT32: ((fmi3Float32 *)t->buf)[i] = (fmi3Float32)v; break;
            case TYPE_INT8: ((fmi3Int8 *)t->buf)[i] = (fmi3Int8)llround(v); break;
            case TYPE_UINT8: ((fmi3UInt8 *)t->buf)[i] = (fmi3UInt8)llround(v); break;
            case TYPE_INT16: ((fmi3Int16 *)t->buf)[i] = (fmi3Int16)llround(v); break;
            case TYPE_UINT16: ((fmi3UInt16 *)t->buf)[i] = (fmi3UInt16)llround(v); break;
            case TYPE_INT32: ((fmi3Int32 *)t->buf)[i] = (fmi3Int32)llround(v); break;
            case TYPE_UINT32: ((fmi3UInt32 *)t->buf)[i] = (fmi3UInt32)llround(v); break;
            case TYPE_INT64: ((fmi3Int64 *)t->buf)[i] = (fmi3Int64)llround(v); break;
            case TYPE_UINT64: ((fmi3UInt64 *)t->buf)[i] = v >= 9.2e18 ? (fmi3UInt64)v : (fmi3UInt64)llround(v); break;
            case TYPE_BOOL3: ((fmi3Boolean *)t->buf)[i] = v != 0.0; break;
            case TYPE_INTEGER2: ((fmi2Integer *)t->buf)[i] = (fmi2Integer)llround(v); break;
            case TYPE_BOOLEAN2: ((fmi2Boolean *)t->buf)[i] = v != 0.0 ? fmi2True : fmi2False; break;
            }
        }
    }
}

#define SET3(T) (int)((fmi3Set##T##TYPE *)t->fn)(p->component, t->vr, t->n, (const fmi3##T *)t->buf, t->n)
#define GET3(T) (int)((fmi3Get##T##TYPE *)t->fn)(p->component, t->vr, t->n, (fmi3##T *)t->buf, t->n)

/* The typed input buffers -> the FMU. */
static int set_typed(Plant *p) {
    int worst = 0;
    for (size_t g = 0; g < p->n_typed; g++) {
        Typed *t = &p->typed[g];
        int s = 0;
        if (t->output) continue;
        switch (t->type) {
        case TYPE_FLOAT32: s = SET3(Float32); break;
        case TYPE_INT8: s = SET3(Int8); break;
        case TYPE_UINT8: s = SET3(UInt8); break;
        case TYPE_INT16: s = SET3(Int16); break;
        case TYPE_UINT16: s = SET3(UInt16); break;
        case TYPE_INT32: s = SET3(Int32); break;
        case TYPE_UINT32: s = SET3(UInt32); break;
        case TYPE_INT64: s = SET3(Int64); break;
        case TYPE_UINT64: s = SET3(UInt64); break;
        case TYPE_BOOL3: s = SET3(Boolean); break;
        case TYPE_INTEGER2:
            s = (int)((fmi2SetIntegerTYPE *)t->fn)(p->component, t->vr, t->n, (const fmi2Integer *)t->buf); break;
        case TYPE_BOOLEAN2:
            s = (int)((fmi2SetBooleanTYPE *)t->fn)(p->component, t->vr, t->n, (const fmi2Boolean *)t->buf); break;
        }
        if (s > 1) return s;
        if (s > worst) worst = s;
    }
    return worst;
}

/* The FMU -> the typed output buffers -> Y. */
static int get_typed(Plant *p, double *Y) {
    int worst = 0;
    const double big = 9007199254740992.0;   /* 2^53 */
    for (size_t g = 0; g < p->n_typed; g++) {
        Typed *t = &p->typed[g];
        int s = 0;
        if (!t->output) continue;
        switch (t->type) {
        case TYPE_FLOAT32: s = GET3(Float32); break;
        case TYPE_INT8: s = GET3(Int8); break;
        case TYPE_UINT8: s = GET3(UInt8); break;
        case TYPE_INT16: s = GET3(Int16); break;
        case TYPE_UINT16: s = GET3(UInt16); break;
        case TYPE_INT32: s = GET3(Int32); break;
        case TYPE_UINT32: s = GET3(UInt32); break;
        case TYPE_INT64: s = GET3(Int64); break;
        case TYPE_UINT64: s = GET3(UInt64); break;
        case TYPE_BOOL3: s = GET3(Boolean); break;
        case TYPE_INTEGER2:
            s = (int)((fmi2GetIntegerTYPE *)t->fn)(p->component, t->vr, t->n, (fmi2Integer *)t->buf); break;
        case TYPE_BOOLEAN2:
            s = (int)((fmi2GetBooleanTYPE *)t->fn)(p->component, t->vr, t->n, (fmi2Boolean *)t->buf); break;
        }
        if (s > 1) return s;
        if (s > worst) worst = s;
        for (size_t i = 0; i < t->n; i++) {
            double v = 0.0;
            switch (t->type) {
            case TYPE_FLOAT32: v = ((fmi3Float32 *)t->buf)[i]; break;
            case TYPE_INT8: v = ((fmi3Int8 *)t->buf)[i]; break;
            case TYPE_UINT8: v = ((fmi3UInt8 *)t->buf)[i]; break;
            case TYPE_INT16: v = ((fmi3Int16 *)t->buf)[i]; break;
            case TYPE_UINT16: v = ((fmi3UInt16 *)t->buf)[i]; break;
            case TYPE_INT32: v = ((fmi3Int32 *)t->buf)[i]; break;
            case TYPE_UINT32: v = ((fmi3UInt32 *)t->buf)[i]; break;
            case TYPE_INT64: {
                fmi3Int64 x = ((fmi3Int64 *)t->buf)[i];
                if (x > (fmi3Int64)big || x < -(fmi3Int64)big) { p->inexact = (long)t->vr[i]; return -6; }
                v = (double)x; break;
            }
            case TYPE_UINT64: {
                fmi3UInt64 x = ((fmi3UInt64 *)t->buf)[i];
                if (x > (fmi3UInt64)big) { p->inexact = (long)t->vr[i]; return -6; }
                v = (double)x; break;
            }
            case TYPE_BOOL3: v = ((fmi3Boolean *)t->buf)[i] ? 1.0 : 0.0; break;
            case TYPE_INTEGER2: v = ((fmi2Integer *)t->buf)[i]; break;
            case TYPE_BOOLEAN2: v = ((fmi2Boolean *)t->buf)[i] ? 1.0 : 0.0; break;
            }
            Y[t->idx[i]] = v;
        }
    }
    return worst;
}

static int set_buffer(Plant *p) {
    int s = 0;
    if (p->n_in)
        s = p->fmi3 ? (int)((fmi3SetFloat64TYPE *)p->set_real)(p->component, p->vr_in, p->n_in, p->u, p->n_in)
                    : (int)((fmi2SetRealTYPE *)p->set_real)(p->component, p->vr_in, p->n_in, p->u);
    if (s > 1 || !p->n_typed) return s;
    int st = set_typed(p);
    return st > s ? st : s;
}

static int set_inputs(Plant *p, const double *Y) {
    for (size_t i = 0; i < p->n_in; i++) p->u[i] = Y[p->in_idx[i]];
    if (p->n_typed) gather_typed(p, Y);
    return set_buffer(p);
}

/* Float64 outputs into their slice of Y, then the typed ones; -6: an inexact 64-bit value. */
static int get_outputs(Plant *p, double *Y) {
    int s = 0;
    if (p->n_out)
        s = p->fmi3 ? (int)((fmi3GetFloat64TYPE *)p->get_real)(p->component, p->vr_out, p->n_out, p->y, p->n_out)
                    : (int)((fmi2GetRealTYPE *)p->get_real)(p->component, p->vr_out, p->n_out, p->y);
    if (s > 1 || !p->n_typed) return s;
    int st = get_typed(p, Y);
    return st < 0 || st > s ? st : s;
}

static int do_step(Plant *p, double t, double h) {
    if (p->fmi3) {
        fmi3Boolean ev = fmi3False, term = fmi3False, early = fmi3False;
        fmi3Float64 last = 0.0;
        int s = (int)((fmi3DoStepTYPE *)p->do_step)(p->component, t, h, fmi3True, &ev, &term, &early, &last);
        p->terminate = term;
        p->early = early;
        if (ev) p->events++;
        return s;
    }
    return (int)((fmi2DoStepTYPE *)p->do_step)(p->component, t, h, fmi2True);
}

/* Step every plant from t over h. Returns -1 if all went well (status
 * Warning is fine: *status says so), else the index of the failing plant with
 * *phase and *status set. gauss_seidel: plants[order[i]] in turn, each
 * reading outputs its predecessors just wrote; else all inputs are read first.
 * A terminate request with status OK or Warning (FMI 3.0 terminateSimulation)
 * lets the step finish, every plant stepped and every output read: phase 4 and
 * the first requesting plant are returned after it. With Discard it stops at
 * once (phase 4, *status 2): that plant's step did not happen. */
static int step_plants(Plant *plants, const long *order, size_t n, double *Y, int gauss_seidel, int *phase,
                       int *status, double t, double h) {
    *status = 0;
    crash_t = t;
    long term = -1;
    if (!gauss_seidel) {
        for (size_t i = 0; i < n; i++) {
            Plant *p = &plants[i];
            for (size_t j = 0; j < p->n_in; j++) p->u[j] = Y[p->in_idx[j]];
            if (p->n_typed) gather_typed(p, Y);
        }
    }
    for (size_t i = 0; i < n; i++) {
        Plant *p = &plants[gauss_seidel ? order[i] : (long)i];
        int s;
        crash_plant = p - plants;       /* a crash in this plant's FMU is named (_crash.c) */
        crash_call = CRASH_SET;
        s = gauss_seidel ? set_inputs(p, Y) : set_buffer(p);
        if (s > 1) { *phase = 1; *status = s; return (int)(p - plants); }
        if (s == 1) *status = 1;
        crash_call = CRASH_STEP;
        s = do_step(p, t, h);
        if (p->terminate && s == 2) { *phase = 4; *status = s; return (int)(p - plants); }
        if (s > 1) { *phase = 2; *status = s; return (int)(p - plants); }
        if (p->early) { *phase = 5; *status = s; return (int)(p - plants); }
        if (s == 1) *status = 1;
        if (p->terminate && term < 0) term = p - plants;
        if (gauss_seidel) {
            crash_call = CRASH_GET;
            s = get_outputs(p, Y);
            if (s == -6) { *phase = 6; *status = 0; return (int)(p - plants); }
            if (s > 1) { *phase = 3; *status = s; return (int)(p - plants); }
        }
    }
    if (!gauss_seidel) {
        for (size_t i = 0; i < n; i++) {
            crash_plant = (sig_atomic_t)i;
            crash_call = CRASH_GET;
            int s = get_outputs(&plants[i], Y);
            if (s == -6) { *phase = 6; *status = 0; return (int)i; }
            if (s > 1) { *phase = 3; *status = s; return (int)i; }
            if (s == 1) *status = 1;
        }
    }
    if (term >= 0) { *phase = 4; return (int)term; }
    return -1;
}

int cosim_step_plants(Plant *plants, const long *order, size_t n, double *Y, int gauss_seidel, int *phase,
                      int *status, double t, double h) {
    int r = step_plants(plants, order, n, Y, gauss_seidel, phase, status, t, h);
    crash_plant = -1;               /* out of the FMUs' calls: a crash elsewhere is not a plant's */
    return r;
}

/* Index of the first NaN or inf in Y[0..n), or -1. */
long cosim_first_nonfinite(const double *Y, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (!isfinite(Y[i])) return (long)i;
    return -1;
}

/* Everything one step needs, so the hot call passes three arguments. */
typedef struct {
    Plant *plants;
    const long *order;
    size_t n;
    double *Y;
    size_t nY;
    int gauss_seidel;
    int check_first;     /* check Y before stepping (when nothing is recorded in between) */
    int phase;
    int status;
    const long *lim_idx; /* run.limits: Y index, low and high bound of each */
    const double *lim_lo;
    const double *lim_hi;
    size_t n_lim;
    long stretched;      /* the last step a stretch made, kept for an interrupt that loses its result */
} Step;

size_t cosim_sizeof_step(void) { return sizeof(Step); }

/* The divergence check: -1 if Y is finite and within its limits, else the
 * index in Y of the first NaN/inf, or of the first signal beyond its limit. */
long cosim_check(const Step *s) {
    long bad = cosim_first_nonfinite(s->Y, s->nY);
    if (bad >= 0) return bad;
    for (size_t i = 0; i < s->n_lim; i++) {
        double v = s->Y[s->lim_idx[i]];
        if (v < s->lim_lo[i] || v > s->lim_hi[i]) return s->lim_idx[i];
    }
    return -1;
}

/* One step of every plant, optionally after the divergence check of Y.
 * Returns -1 if all went well, n (the number of plants) if all stepped but
 * some warned, 0..n-1 the failing plant (phase and status set in s), or
 * -2 - i if Y[i] failed the check (nothing was stepped). */
long cosim_step(Step *s, double t, double h) {
    if (s->check_first) {
        long bad = cosim_check(s);
        if (bad >= 0) return -2 - bad;
    }
    long r = cosim_step_plants(s->plants, s->order, s->n, s->Y, s->gauss_seidel, &s->phase, &s->status, t, h);
    if (r < 0 && s->status == 1) return (long)s->n;  /* all stepped, some warned */
    return r;
}

/* Steps k .. k + n - 1 of a stretch in which the step loop has nothing else to do
 * (no controller, record, event or link is due: cosim/orchestrator.py decides):
 * each checks Y and then steps every plant from t = k h, exactly the calls
 * the loop would have made one by one. Returns -1 if all n went well, else the
 * result of the first step that did not (as cosim_step's), that step in *at.
 * s->stretched is the last step made: a Ctrl-C during the call raises in the
 * loop as the call returns, before its result is kept, and the loop reads it there. */
long cosim_step_stretch(Step *s, long k, long n, double h, long *at) {
    int check_first = s->check_first;
    long r = -1;
    s->check_first = 1;
    for (long j = k; j < k + n; j++) {
        r = cosim_step(s, (double)j * h, h);
        if (r != -1) {
            *at = j;
            break;
        }
        s->stretched = j;
    }
    s->check_first = check_first;
    return r;
}
