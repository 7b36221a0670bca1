/* cosim_fmi2.c: FMI 2.0 co-simulation glue shared by the project's plants.
 *
 * Implements the FMI 2.0 co-simulation state machine once (FMI 2.0.4, section
 * 4.2.4: instantiated, initialization mode, stepComplete, terminated, error)
 * over the model interface of cosim_model.h. Each model supplies model_init,
 * model_outputs, model_step and model_free. cosim/build.py copies this file
 * into every source FMU.
 *
 * Every function checks, before it touches anything, that the instance is in
 * a state the standard's table allows it in, that every pointer it will read
 * or write is not NULL, and for fmi2Set* that each value reference names a
 * variable of that type settable in the current state (VR_SETTABLE, generated
 * from the model description's causality, variability and initial). A refused
 * call logs why and returns fmi2Error; as section 2.1.3 says of fmi2Error, the
 * instance then cannot continue: it enters the error state, where only
 * fmi2Get* (for debugging), fmi2SetDebugLogging, fmi2Reset and
 * fmi2FreeInstance are allowed.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cosim_model.h"

void model_log(ModelInstance *m, fmi2Status status, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!m || !m->cb.logger) return;
    if (status == fmi2OK && !m->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->cb.logger(m->cb.componentEnvironment, m->instance_name, status,
                 status == fmi2OK ? "logAll" : "logStatusError", "%s", buf);
}

static void uri_to_path(const char *uri, char *out, size_t n) {
    const char *p = uri ? uri : "";
    if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file://", 7) == 0) p += 7;
    else if (strncmp(p, "file:", 5) == 0) p += 5;
    size_t k = 0;
    for (; *p && k + 1 < n; p++) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            out[k++] = (char)strtol(hex, NULL, 16);
            p += 2;
        } else {
            out[k++] = *p;
        }
    }
    out[k] = 0;
    if (k > 0 && out[k - 1] == '/') out[k - 1] = 0;
}

/* Allowed states of each function (the co-simulation table of section 4.2.4). */
#define ANY_STATE (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR)
#define MASK_GET (STATE_INITIALIZATION | STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR)
#define MASK_SET (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP_COMPLETE)
#define MASK_STATUS (STATE_STEP_COMPLETE | STATE_TERMINATED)

static const char *state_name(ModelState s) {
    switch (s) {
    case STATE_INSTANTIATED: return "instantiated";
    case STATE_INITIALIZATION: return "initialization mode";
    case STATE_STEP_COMPLETE: return "stepComplete";
    case STATE_TERMINATED: return "terminated";
    default: return "error";
    }
}

/* Log an error, put the instance in the error state and return fmi2Error. */
static fmi2Status fail(ModelInstance *m, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    model_log(m, fmi2Error, "%s", buf);
    m->fmi_state = STATE_ERROR;
    return fmi2Error;
}

/* fmi2OK if instance m may call fn now; else fmi2Error (logged, error state). */
static fmi2Status check_state(ModelInstance *m, int allowed, const char *fn) {
    if (m->fmi_state & allowed) return fmi2OK;
    return fail(m, "%s may not be called in state %s (FMI 2.0 section 4.2.4)", fn, state_name(m->fmi_state));
}

/* The instance behind c, or NULL if c is NULL or fn may not be called now
 * (*status then holds fmi2Error). */
static ModelInstance *enter(fmi2Component c, int allowed, const char *fn, fmi2Status *status) {
    ModelInstance *m = (ModelInstance *)c;
    *status = fmi2Error;
    if (!m || check_state(m, allowed, fn) != fmi2OK) return NULL;
    *status = fmi2OK;
    return m;
}

#define ENTER(c, allowed, fn)                                    \
    fmi2Status status_;                                          \
    ModelInstance *m = enter((c), (allowed), (fn), &status_);    \
    if (!m) return status_

int model_substeps(ModelInstance *m, double h, double rate, int min_n) {
    double need = ceil(h * rate);
    if (!(need <= MAX_SUBSTEPS) || min_n > MAX_SUBSTEPS) {
        model_log(m, fmi2Error, "a step of %g s needs %g sub-steps (at least %d asked), more than the %d allowed: "
                  "reduce the step size or the stiffness, or check for a parameter that is not a number",
                  h, need, min_n, MAX_SUBSTEPS);
        return 0;
    }
    return need > min_n ? (int)need : min_n;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    ENTER(c, ANY_STATE, "fmi2SetDebugLogging");
    if (n > 0 && !cats) return fail(m, "fmi2SetDebugLogging: categories is NULL with nCategories = %zu", n);
    for (size_t k = 0; k < n; k++)
        if (!cats[k]) return fail(m, "fmi2SetDebugLogging: categories[%zu] is NULL", k);
    m->logging_on = loggingOn;
    return fmi2OK;
}

static void set_start_values(ModelInstance *m) {
    for (int vr = 0; vr < N_VR; vr++) {
        m->r[vr] = REAL_START[vr];
        m->i[vr] = INTEGER_START[vr];
    }
    m->time = 0.0;
    m->dirty = 1;
    m->fmi_state = STATE_INSTANTIATED;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)visible;
    if (!functions || !functions->logger) return NULL;  /* nowhere to say why */
    const char *why = NULL;
    if (!instanceName || !instanceName[0]) why = "instanceName is NULL or empty";
    else if (fmuType != fmi2CoSimulation) why = "this FMU supports co-simulation only";
    else if (!guid || strcmp(guid, MODEL_GUID) != 0) why = "the GUID does not match the model description's";
    if (why) {
        functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error,
                          "logStatusError", "fmi2Instantiate: %s (GUID %s, expected %s)", why,
                          guid ? guid : "(null)", MODEL_GUID);
        return NULL;
    }
    ModelInstance *m = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (!m) return NULL;
    m->cb = *functions;
    snprintf(m->instance_name, sizeof m->instance_name, "%s", instanceName);
    m->logging_on = loggingOn;
    m->outputs_before_step = 1;
    set_start_values(m);
    uri_to_path(resourceLocation, m->resource_dir, sizeof m->resource_dir);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m) return;
    model_free(m);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                               fmi2Real startTime, fmi2Boolean stopDefined, fmi2Real stopTime) {
    (void)tolDefined; (void)tol;
    ENTER(c, STATE_INSTANTIATED, "fmi2SetupExperiment");
    if (!isfinite(startTime)) return fail(m, "fmi2SetupExperiment: startTime = %g is not finite", startTime);
    if (stopDefined && !(stopTime >= startTime))
        return fail(m, "fmi2SetupExperiment: stopTime = %g is not at or after startTime = %g", stopTime, startTime);
    m->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(c, STATE_INSTANTIATED, "fmi2EnterInitializationMode");
    m->fmi_state = STATE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(c, STATE_INITIALIZATION, "fmi2ExitInitializationMode");
    if (model_init(m) != 0) {  /* the model logged why */
        m->fmi_state = STATE_ERROR;
        return fmi2Error;
    }
    model_outputs(m);
    m->dirty = 0;
    m->fmi_state = STATE_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER(c, STATE_STEP_COMPLETE, "fmi2Terminate");
    m->fmi_state = STATE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER(c, ANY_STATE, "fmi2Reset");
    model_free(m);
    m->state = NULL;
    set_start_values(m);
    return fmi2OK;
}

/* Check the arguments of fmi2Get* (set = 0) or fmi2Set* (set = 1) of variables of `type`. */
static fmi2Status check_vrs(ModelInstance *m, const fmi2ValueReference vr[], size_t nvr, const void *value,
                            int type, int set, const char *fn) {
    if (check_state(m, set ? MASK_SET : MASK_GET, fn) != fmi2OK) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(m, "%s: %s is NULL with nvr = %zu", fn, vr ? "value" : "vr", nvr);
    int bit = m->fmi_state == STATE_INSTANTIATED ? SET_INSTANTIATED
              : m->fmi_state == STATE_INITIALIZATION ? SET_INITIALIZATION : SET_STEP;
    for (size_t k = 0; k < nvr; k++) {
        unsigned v = vr[k];
        if (v >= N_VR || VR_TYPE[v] != type || !type)
            return fail(m, "%s: value reference %u is not a variable of this type", fn, v);
        if (set && !(VR_SETTABLE[v] & bit))
            return fail(m, "%s: %s (value reference %u) is a%s %s, which may not be set in state %s "
                        "(FMI 2.0 section 4.2.4)", fn, VR_NAME[v], v,
                        VR_KIND[v][0] && strchr("aeiou", VR_KIND[v][0]) ? "n" : "", VR_KIND[v],
                        state_name(m->fmi_state));
    }
    return fmi2OK;
}

/* Outputs from the current inputs: only in stepComplete, where the model's
 * state is initialised (in the error state the values are for debugging). */
static void refresh(ModelInstance *m) {
    if (m->dirty && m->fmi_state == STATE_STEP_COMPLETE) {
        model_outputs(m);
        m->dirty = 0;
    }
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m || check_vrs(m, vr, nvr, value, 'r', 0, "fmi2GetReal") != fmi2OK) return fmi2Error;
    refresh(m);
    for (size_t k = 0; k < nvr; k++) value[k] = m->r[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m || check_vrs(m, vr, nvr, value, 'r', 1, "fmi2SetReal") != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) m->r[vr[k]] = value[k];
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m || check_vrs(m, vr, nvr, value, 'i', 0, "fmi2GetInteger") != fmi2OK) return fmi2Error;
    refresh(m);
    for (size_t k = 0; k < nvr; k++) value[k] = m->i[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m || check_vrs(m, vr, nvr, value, 'i', 1, "fmi2SetInteger") != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) m->i[vr[k]] = value[k];
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m || check_vrs(m, vr, nvr, value, 'b', 0, "fmi2GetBoolean") != fmi2OK) return fmi2Error;
    refresh(m);
    for (size_t k = 0; k < nvr; k++) value[k] = m->i[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m || check_vrs(m, vr, nvr, value, 'b', 1, "fmi2SetBoolean") != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) m->i[vr[k]] = value[k] ? 1 : 0;
    m->dirty = 1;
    return fmi2OK;
}

/* The models have no String variables: only nvr = 0 passes. */
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m) return fmi2Error;
    return check_vrs(m, vr, nvr, value, 0, 0, "fmi2GetString");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m) return fmi2Error;
    return check_vrs(m, vr, nvr, value, 0, 1, "fmi2SetString");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c, STATE_STEP_COMPLETE, "fmi2DoStep");
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0))
        return fail(m, "fmi2DoStep: currentCommunicationPoint = %g and communicationStepSize = %g: "
                    "both must be finite and the step size > 0 (FMI 2.0 section 4.2.2)", t, h);
    m->time = t;
    if (m->outputs_before_step) refresh(m);
    if (model_step(m, h) != 0) {  /* the model logged why */
        m->fmi_state = STATE_ERROR;
        return fmi2Error;
    }
    m->time = t + h;
    model_outputs(m);
    m->dirty = 0;
    return fmi2OK;
}

/* Only allowed in stepInProgress, which these synchronous models never enter. */
fmi2Status fmi2CancelStep(fmi2Component c) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m) return fmi2Error;
    return check_state(m, 0, "fmi2CancelStep");
}

/* Section 4.2.3: a status is only available after fmi2DoStep returned fmi2Pending
 * or fmi2Discard, which it never does here: fmi2Discard, "not available". */
static fmi2Status no_status(fmi2Component c, const void *value, const char *fn) {
    ENTER(c, MASK_STATUS, fn);
    if (!value) return fail(m, "%s: value is NULL", fn);
    model_log(m, fmi2Warning, "%s: no status is available (fmi2DoStep never returns fmi2Pending or fmi2Discard)",
              fn);
    return fmi2Discard;
}
#define STATUS_FUNCTION(name, T)                                     \
    fmi2Status name(fmi2Component c, const fmi2StatusKind s, T *v) { \
        (void)s;                                                     \
        return no_status(c, v, #name);                               \
    }
STATUS_FUNCTION(fmi2GetStatus, fmi2Status)
STATUS_FUNCTION(fmi2GetRealStatus, fmi2Real)
STATUS_FUNCTION(fmi2GetIntegerStatus, fmi2Integer)
STATUS_FUNCTION(fmi2GetBooleanStatus, fmi2Boolean)
STATUS_FUNCTION(fmi2GetStringStatus, fmi2String)

/* Functions of capabilities the model description does not claim
 * (canGetAndSetFMUstate, providesDirectionalDerivative, ...): an importer must not call them. */
static fmi2Status unsupported(fmi2Component c, const char *fn) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m) return fmi2Error;
    return fail(m, "%s is not supported by this model (its capability flag is false)", fn);
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)s; (void)n; return unsupported(c, "fmi2SerializedFMUstateSize"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)s; (void)b; (void)n; return unsupported(c, "fmi2SerializeFMUstate"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)b; (void)n; (void)s; return unsupported(c, "fmi2DeSerializeFMUstate"); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
