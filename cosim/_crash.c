/* _crash.c: a fatal signal inside a plant's FMU call is named before the process ends.
 *
 * A third-party FMU may crash (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT) in the
 * calls the step loop makes every step. Nothing can safely run in the process
 * after that, so the run ends there; but without this the user saw only
 * "Segmentation fault". The stepper (_stepper.c) records which plant and which
 * call it is in (two stores per call); the handler writes one line naming the
 * plant, the call, the signal, the simulated time and where the trace is kept
 * (up to its last closed chunk: `cosim trace info` reads it, status
 * unfinished), with async-signal-safe calls only, then hands the signal to the
 * handler there was before (Python's faulthandler, if enabled) or the default
 * action, so the process ends with that signal as it would have.
 *
 * A controller's step is marked the same way by cosim/_fast.c's controller_call (the
 * controller's name and the step's time): a crash in it, or in a library it calls, names
 * the controller.
 *
 * cosim_crash_context() (called by cosim/stepper.py for each run's plants)
 * copies the plant names and the trace path and installs the handler once.
 * cosim_crash_mark() (cosim/native.py's crash_marked, around cosim/fmu.py's
 * calls through fmpy) names a plant's other FMU calls the same way:
 * instantiation, initialisation, start values, terminate and free; and around a
 * controller's reset (cosim/wiring.py), the controller.
 */
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static volatile sig_atomic_t crash_plant = -1;  /* the plant whose FMU is being called, or -1 */
static volatile sig_atomic_t crash_call;        /* CRASH_SET, CRASH_STEP, CRASH_GET */
static volatile double crash_t;                 /* the step's start time, s */
static const char *volatile crash_controller;   /* the name of the controller whose step runs, or NULL */
static volatile double crash_controller_t;      /* that step's time, s */
static char **crash_names;
static size_t crash_n;
static char *crash_trace;
static struct sigaction crash_previous[32];
static int crash_installed;
static char crash_stack[1 << 16];               /* a crash by stack overflow needs another stack */

enum { CRASH_SET = 1, CRASH_STEP, CRASH_GET };
static const int crash_signals[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};
static const char *const crash_signal_names[] = {"SIGSEGV", "SIGBUS", "SIGFPE", "SIGILL", "SIGABRT"};

#define CRASH_LINE 2048

static size_t crash_put(char *b, size_t at, const char *s) {
    while (s && *s && at < CRASH_LINE - 1) b[at++] = *s++;
    return at;
}

/* t in seconds with up to 9 decimals, trailing zeros dropped (no printf in a signal handler) */
static size_t crash_put_time(char *b, size_t at, double t) {
    char digits[32];
    int neg = t < 0, n = 0;
    unsigned long long ns = (unsigned long long)((neg ? -t : t) * 1e9 + 0.5), whole = ns / 1000000000ULL;
    unsigned long long frac = ns % 1000000000ULL;
    if (neg) at = crash_put(b, at, "-");
    do { digits[n++] = (char)('0' + whole % 10); whole /= 10; } while (whole && n < 20);
    while (n && at < CRASH_LINE - 1) b[at++] = digits[--n];
    if (frac) {
        char f[10] = "000000000";
        for (int k = 8; k >= 0; k--) { f[k] = (char)('0' + frac % 10); frac /= 10; }
        int end = 9;
        while (end > 0 && f[end - 1] == '0') end--;
        f[end] = '\0';
        at = crash_put(b, at, ".");
        at = crash_put(b, at, f);
    }
    return at;
}

/* A plant's FMU call outside the step loop (instantiation, initialisation, a start value,
 * terminate) or a controller's reset, marked by cosim_crash_mark: copies, so that the handler
 * reads no Python memory. */
static char crash_marked_name[256], crash_marked_call[128];
static volatile sig_atomic_t crash_marked;        /* 0, or CRASH_MARKED_PLANT or CRASH_MARKED_CONTROLLER */
enum { CRASH_MARKED_PLANT = 1, CRASH_MARKED_CONTROLLER };
static const char *const crash_controller_fix =
    "\n  fix: the controller, or a library it calls, has a bug, or cannot take these inputs or "
    "parameters: try its step alone on them, and report it to whoever made it\n";

/* "\nerror: <kind> '<name>' crashed (<signal>) <where>" */
static size_t crash_head(char *b, const char *kind, const char *name, int which, const char *where) {
    size_t at = crash_put(b, 0, "\nerror: ");
    at = crash_put(b, at, kind);
    at = crash_put(b, at, " '");
    at = crash_put(b, at, name);
    at = crash_put(b, at, "' crashed (");
    at = crash_put(b, at, crash_signal_names[which]);
    at = crash_put(b, at, ") ");
    return crash_put(b, at, where);
}

static void crash_handler(int sig) {
    int which = -1;
    for (int k = 0; k < (int)(sizeof crash_signals / sizeof crash_signals[0]); k++)
        if (crash_signals[k] == sig) which = k;
    long plant = crash_plant;
    char b[CRASH_LINE];
    size_t at = 0;
    const char *controller = crash_controller;
    int in_loop = 0;       /* the step loop's own calls: the trace is being written */
    const char *fix = "\n  fix: the FMU has a bug, or cannot take these inputs or parameters: run it alone "
                      "(fmpy simulate), and report it to whoever made it\n";
    if (plant >= 0 && (size_t)plant < crash_n && which >= 0) {
        static const char *const calls[] = {"", "setting its inputs", "doStep", "getting its outputs"};
        at = crash_head(b, "plant", crash_names[plant], which, "in its FMU, ");
        at = crash_put(b, at, calls[crash_call >= CRASH_SET && crash_call <= CRASH_GET ? crash_call : 0]);
        at = crash_put(b, at, ", in the step from t = ");
        at = crash_put_time(b, at, crash_t);
        at = crash_put(b, at, " s: the process ends here");
        in_loop = 1;
    } else if (controller && which >= 0) {
        at = crash_head(b, "controller", controller, which, "in its step at t = ");
        at = crash_put_time(b, at, crash_controller_t);
        at = crash_put(b, at, " s: the process ends here");
        in_loop = 1;
        fix = crash_controller_fix;
    } else if (crash_marked && which >= 0) {
        int plant_marked = crash_marked == CRASH_MARKED_PLANT;
        at = crash_head(b, plant_marked ? "plant" : "controller", crash_marked_name, which,
                        plant_marked ? "in its FMU, " : "in its ");
        at = crash_put(b, at, crash_marked_call);
        at = crash_put(b, at, ": the process ends here");
        if (!plant_marked) fix = crash_controller_fix;
    }
    if (in_loop && crash_trace && *crash_trace) {
        at = crash_put(b, at, "; its trace up to the last closed chunk is kept: cosim trace info ");
        at = crash_put(b, at, crash_trace);
    }
    if (at) {
        at = crash_put(b, at, fix);
        ssize_t ignored = write(2, b, at);
        (void)ignored;
    }
    crash_plant = -1;
    crash_controller = NULL;
    crash_marked = 0;
    sigaction(sig, &crash_previous[sig < 32 ? sig : 0], NULL);   /* faulthandler's, or the default */
    raise(sig);
}

static void crash_install(void) {
    if (crash_installed) return;
    crash_installed = 1;
    stack_t old;
    if (sigaltstack(NULL, &old) == 0 && (old.ss_flags & SS_DISABLE)) {
        stack_t ss = {.ss_sp = crash_stack, .ss_size = sizeof crash_stack, .ss_flags = 0};
        sigaltstack(&ss, NULL);
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = crash_handler;
    sa.sa_flags = SA_ONSTACK | SA_NODEFER;
    sigemptyset(&sa.sa_mask);
    for (size_t k = 0; k < sizeof crash_signals / sizeof crash_signals[0]; k++)
        sigaction(crash_signals[k], &sa, &crash_previous[crash_signals[k]]);
}

static void crash_copy(char *to, size_t size, const char *from) {
    size_t k = 0;
    while (from && from[k] && k < size - 1) { to[k] = from[k]; k++; }
    to[k] = '\0';
}

/* Mark a call of a plant's FMU outside the step loop (controller 0: "instantiate", "terminate") or
 * of a controller's (controller 1: "reset"): a fatal signal until the next mark names them.
 * name NULL: unmark. */
void cosim_crash_mark(const char *name, const char *call, int controller) {
    crash_marked = 0;
    if (!name) return;
    crash_copy(crash_marked_name, sizeof crash_marked_name, name);
    crash_copy(crash_marked_call, sizeof crash_marked_call, call);
    crash_install();
    crash_marked = controller ? CRASH_MARKED_CONTROLLER : CRASH_MARKED_PLANT;
}

/* The names of this run's plants (in the stepper's order) and its trace ("" or NULL: none). Returns 0, or -1
 * if out of memory (then no plant is named). */
int cosim_crash_context(const char *const *names, size_t n, const char *trace) {
    crash_plant = -1;
    char **copy = calloc(n ? n : 1, sizeof *copy);
    char *trace_copy = strdup(trace ? trace : "");
    if (!copy || !trace_copy) { free(copy); free(trace_copy); return -1; }
    for (size_t i = 0; i < n; i++)
        if (!(copy[i] = strdup(names[i]))) {
            for (size_t j = 0; j < i; j++) free(copy[j]);
            free(copy); free(trace_copy);
            return -1;
        }
    char **old = crash_names;
    size_t old_n = crash_n;
    char *old_trace = crash_trace;
    crash_names = copy;        /* the handler reads these only while a plant call is marked (crash_plant >= 0) */
    crash_n = n;
    crash_trace = trace_copy;
    for (size_t i = 0; i < old_n; i++) free(old[i]);
    free(old);
    free(old_trace);
    crash_install();
    return 0;
}
