/* A generic FMI 2.0 co-simulation slave over an array of reals. A model's C file
 * includes its generated vars.h (MODEL_IDENTIFIER, MODEL_GUID, N_REALS, the VR_
 * defines and model_defaults(), the start values), defines its internal state
 *   typedef struct {...} ModelState;            zeroed at instantiation and reset
 *   int  model_init(double *r, ModelState *x, char *msg, size_t n);  0 ok, 2 error
 *   int  model_step(double *r, ModelState *x, double t, double h, char *msg, size_t n);
 *                                               0 ok, 1 warning, 2 discard, 3 error, 4 fatal
 * then includes this file. Only Real variables; the others are refused. On an error
 * model_init and model_step write their reason into msg (n bytes). */
#include <stdlib.h>
#include <string.h>
#include <stdio.h>
#include "fmi2Functions.h"

typedef struct {
    double r[N_REALS];
    ModelState x;
    double time;
    fmi2CallbackFunctions cb;
    char name[128];                  /* a copy: the caller's string need not outlive the call */
    int logging;
    fmi2Status last;
} Slave;

static void logmsg(Slave *s, fmi2Status st, const char *cat, const char *msg) {
    if (s->cb.logger && (s->logging || st >= fmi2Warning))
        s->cb.logger(s->cb.componentEnvironment, s->name, st, cat, "%s", msg);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    ((Slave *)c)->logging = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    (void)location; (void)visible;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, MODEL_GUID) != 0) return NULL;
    Slave *s = (Slave *)calloc(1, sizeof(Slave));
    if (!s) return NULL;
    if (cb) s->cb = *cb;
    snprintf(s->name, sizeof s->name, "%s", name ? name : "");
    s->logging = logging;
    model_defaults(s->r);
    return s;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    ((Slave *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Slave *s = (Slave *)c;
    char msg[256] = "initialisation failed";
    if (model_init(s->r, &s->x, msg, sizeof msg) != 0) {
        logmsg(s, fmi2Error, "logStatusError", msg);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    Slave *s = (Slave *)c;
    model_defaults(s->r);
    memset(&s->x, 0, sizeof s->x);
    s->time = 0.0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Slave *s = (Slave *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REALS) return fmi2Error;
        v[i] = s->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Slave *s = (Slave *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REALS) return fmi2Error;
        s->r[vr[i]] = v[i];
    }
    return fmi2OK;
}

#define NO_VARIABLES(fn, T)                                                        \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v) { \
        (void)c; (void)vr; (void)v;                                                \
        return n == 0 ? fmi2OK : fmi2Error;                                        \
    }
NO_VARIABLES(fmi2GetInteger, fmi2Integer *)
NO_VARIABLES(fmi2GetBoolean, fmi2Boolean *)
NO_VARIABLES(fmi2GetString, fmi2String *)
NO_VARIABLES(fmi2SetInteger, const fmi2Integer *)
NO_VARIABLES(fmi2SetBoolean, const fmi2Boolean *)
NO_VARIABLES(fmi2SetString, const fmi2String *)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *st) { (void)c; (void)st; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate st) { (void)c; (void)st; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *st) { (void)c; (void)st; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate st, size_t *n) {
    (void)c; (void)st; (void)n; return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t n) {
    (void)c; (void)st; (void)b; (void)n; return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *st) {
    (void)c; (void)b; (void)n; (void)st; return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    Slave *s = (Slave *)c;
    char msg[256] = "";
    int rc = model_step(s->r, &s->x, t, h, msg, sizeof msg);
    static const fmi2Status map[] = {fmi2OK, fmi2Warning, fmi2Discard, fmi2Error};
    fmi2Status st = (rc >= 0 && rc <= 3) ? map[rc] : fmi2Fatal;
    if (st != fmi2OK) logmsg(s, st, st == fmi2Warning ? "logStatusWarning" : "logStatusError", msg);
    if (st <= fmi2Warning) s->time = t + h;
    s->last = st;
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k; *v = ((Slave *)c)->last; return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((Slave *)c)->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)c; (void)k; *v = fmi2False; return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
