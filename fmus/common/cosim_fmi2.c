/* cosim_fmi2.c: FMI 2.0 co-simulation glue shared by the project's plants.
 *
 * Implements the FMI 2.0 state machine once (instantiate, setup, initialization
 * mode, set/get, doStep, terminate, free) over the model interface of
 * cosim_model.h. Each model supplies model_init, model_outputs, model_step and
 * model_free. cosim/build.py copies this file into every source FMU.
 */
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

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    ((ModelInstance *)c)->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)visible;
    if (fmuType != fmi2CoSimulation) return NULL;
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "GUID %s does not match %s", guid ? guid : "(null)", MODEL_GUID);
        return NULL;
    }
    ModelInstance *m = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (!m) return NULL;
    m->cb = *functions;
    snprintf(m->instance_name, sizeof m->instance_name, "%s", instanceName ? instanceName : "");
    m->logging_on = loggingOn;
    for (int vr = 0; vr < N_VR; vr++) {
        m->r[vr] = REAL_START[vr];
        m->i[vr] = INTEGER_START[vr];
    }
    uri_to_path(resourceLocation, m->resource_dir, sizeof m->resource_dir);
    m->dirty = 1;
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
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stopTime;
    ((ModelInstance *)c)->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelInstance *m = (ModelInstance *)c;
    if (model_init(m) != 0) return fmi2Error;
    m->initialized = 1;
    model_outputs(m);
    m->dirty = 0;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *m = (ModelInstance *)c;
    model_free(m);
    m->state = NULL;
    m->initialized = 0;
    for (int vr = 0; vr < N_VR; vr++) {
        m->r[vr] = REAL_START[vr];
        m->i[vr] = INTEGER_START[vr];
    }
    m->dirty = 1;
    return fmi2OK;
}

static fmi2Status check_vrs(ModelInstance *m, const fmi2ValueReference vr[], size_t nvr, int type,
                            const char *fn) {
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_VR || VR_TYPE[vr[k]] != type) {
            model_log(m, fmi2Error, "%s: value reference %u is not a variable of this type", fn,
                      (unsigned)vr[k]);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

static void refresh(ModelInstance *m) {
    if (m->dirty && m->initialized) {
        model_outputs(m);
        m->dirty = 0;
    }
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (check_vrs(m, vr, nvr, 'r', "fmi2GetReal") != fmi2OK) return fmi2Error;
    refresh(m);
    for (size_t k = 0; k < nvr; k++) value[k] = m->r[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (check_vrs(m, vr, nvr, 'r', "fmi2SetReal") != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) m->r[vr[k]] = value[k];
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (check_vrs(m, vr, nvr, 'i', "fmi2GetInteger") != fmi2OK) return fmi2Error;
    refresh(m);
    for (size_t k = 0; k < nvr; k++) value[k] = m->i[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (check_vrs(m, vr, nvr, 'i', "fmi2SetInteger") != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) m->i[vr[k]] = value[k];
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (check_vrs(m, vr, nvr, 'b', "fmi2GetBoolean") != fmi2OK) return fmi2Error;
    refresh(m);
    for (size_t k = 0; k < nvr; k++) value[k] = m->i[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ModelInstance *m = (ModelInstance *)c;
    if (check_vrs(m, vr, nvr, 'b', "fmi2SetBoolean") != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) m->i[vr[k]] = value[k] ? 1 : 0;
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    model_log((ModelInstance *)c, fmi2Error, "fmi2GetString: this model has no String variables");
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    model_log((ModelInstance *)c, fmi2Error, "fmi2SetString: this model has no String variables");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *m = (ModelInstance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!m->initialized) {
        model_log(m, fmi2Error, "fmi2DoStep called before fmi2ExitInitializationMode");
        return fmi2Error;
    }
    m->time = t;
    refresh(m);
    if (model_step(m, h) != 0) return fmi2Error;
    m->time = t + h;
    model_outputs(m);
    m->dirty = 0;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

static fmi2Status no_status(fmi2Component c) {
    model_log((ModelInstance *)c, fmi2Error, "asynchronous status is not supported");
    return fmi2Discard;
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { (void)s; (void)v; return no_status(c); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) { (void)s; (void)v; return no_status(c); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { (void)s; (void)v; return no_status(c); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { (void)s; (void)v; return no_status(c); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { (void)s; (void)v; return no_status(c); }

static fmi2Status unsupported(fmi2Component c, const char *fn) {
    model_log((ModelInstance *)c, fmi2Error, "%s is not supported by this model", fn);
    return fmi2Error;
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
