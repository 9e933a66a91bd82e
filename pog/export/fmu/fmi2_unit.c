/* fmi2_unit.c - an FMI 2.0 unit (Model Exchange and Co-Simulation) around one model
   compiled by pog.

   The model is L(t, p, w) x' = r(t, x, u, p, w), y = h(t, x, u, p, w) (pog.compile):
   states x, inputs u, constant parameters p (tunable), run-time values w (the discrete
   values of control blocks: modes, table segments). Included by fmu.c after the model's
   complete source (model.c: sizes, model functions, kernels) and the unit's data
   (fmu_data.h: start values, value references, band orderings, events, schedules).

   Model Exchange: x' = L⁻¹ r is solved with L's band LU (the ordering of pog's kernels);
   the zero-crossing functions g of the control blocks are the event indicators (a
   function whose block events cannot fire in the current mode reads +1); at an event the
   block events whose guard holds and whose function crossed zero in their direction since
   the last step assign their discrete values; the scheduled assignments (time tables,
   switch schedules) are time events. The run's own zero crossings (pog.ZeroCrossing as an
   expression) are event indicators too; a terminal one ends the run.

   Co-Simulation: each step runs pog's compiled Rodas4 (pog_rodas) from the communication
   point to the next, the inputs held, stopping at the scheduled times and at block events
   (located on the dense output) to assign the discrete values, as pog.simulate does; at a
   terminal zero crossing the step ends there with fmi2Discard (status fmi2Terminated). */
#include <stdarg.h>
#include <stdio.h>
#include "fmi2.h"

#define FMU_MAX1(n) ((n) > 0 ? (n) : 1)

enum { MODE_INSTANTIATED, MODE_INIT, MODE_EVENT, MODE_CONT, MODE_STEP, MODE_TERMINATED,
       MODE_ERROR };

typedef struct {
    fmi2Type type;
    char name[256];
    fmi2CallbackFunctions cb;
    int logging, mode;
    int terminated;                 /* a terminal event of the run ended it */
    double t, t_start;
    double x[FMU_MAX1(POG_N)], u[FMU_MAX1(POG_M)], p[FMU_MAX1(FMU_NP)], w[FMU_MAX1(POG_NW)];
    double g_prev[FMU_MAX1(POG_NEV)];
    int sk;                         /* next scheduled entry */
    double h;                       /* Co-Simulation: Rodas step size carried between steps */
    double rtol, atol;
    double stats[6];
    /* L's band LU (Model Exchange) */
    double lv[FMU_MAX1(POG_NL)], lab[FMU_MAX1(FMU_LLD * POG_N)], ltmp[FMU_MAX1(POG_N)];
    int lpiv[FMU_MAX1(POG_N) + 1];
} unit;

static void say(unit *c, fmi2Status s, const char *category, const char *fmt, ...) {
    char msg[1024];
    va_list ap;
    if (!c->cb.logger) return;
    if (s == fmi2OK && !c->logging) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->cb.logger(c->cb.componentEnvironment, c->name, s, category, "%s", msg);
}

static fmi2Status fail(unit *c, const char *fn, const char *why) {
    say(c, fmi2Error, "logStatusError", "%s: %s", fn, why);
    return fmi2Error;
}

/* ---- discrete side ------------------------------------------------------------------ */

static int guard_holds(const unit *c, int k) {
    for (int j = FMU_DE_WHEN_OFF[k]; j < FMU_DE_WHEN_OFF[k + 1]; j++)
        if (c->w[FMU_DE_WHEN_I[j]] != FMU_DE_WHEN_V[j]) return 0;
    return 1;
}

static void assign(unit *c, int k) {
    for (int j = FMU_DE_SET_OFF[k]; j < FMU_DE_SET_OFF[k + 1]; j++)
        c->w[FMU_DE_SET_I[j]] = FMU_DE_SET_V[j];
}

/* the scheduled assignments at or before t (ties of time: in pog's order; crossed() is
   the kernels' own test of rodas.c) */
static int apply_schedule(unit *c, double t) {
    int any = 0;
    while (c->sk < FMU_NS && FMU_SCH_T[c->sk] <= t + 1e-12 * (fabs(t) > 1 ? fabs(t) : 1)) {
        for (int j = FMU_SCH_OFF[c->sk]; j < FMU_SCH_OFF[c->sk + 1]; j++)
            c->w[FMU_SCH_I[j]] = FMU_SCH_V[j];
        c->sk++;
        any = 1;
    }
    return any;
}

/* the event indicators: g_j where a block event on function j can fire or j is a zero
   crossing of the run, else +1 */
static void indicators(unit *c, double *g) {
#if POG_NEV > 0
    double raw[POG_NEV];
    pog_events(c->t, c->x, c->u, c->p, c->w, raw);
    for (int j = 0; j < POG_NEV; j++) g[j] = 1.0;
    for (int k = 0; k < FMU_NDE; k++)
        if (guard_holds(c, k)) g[FMU_DE_FUN[k]] = raw[FMU_DE_FUN[k]];
    for (int k = 0; k < FMU_NUE; k++) g[FMU_UE_FUN[k]] = raw[FMU_UE_FUN[k]];
#else
    (void)c; (void)g;
#endif
}

/* the block events that fired between the indicators g_prev and now: each assigns its
   values when its guard held before this event and its function crossed in its
   direction. Returns whether any fired. */
static int fire_block_events(unit *c) {
#if POG_NEV > 0
    double g[POG_NEV];
    int fired[FMU_MAX1(FMU_NDE)], any = 0;
    indicators(c, g);
    for (int k = 0; k < FMU_NDE; k++) {
        int j = FMU_DE_FUN[k];
        fired[k] = guard_holds(c, k) && crossed(c->g_prev[j], g[j], (double)FMU_DE_DIR[k]);
    }
    for (int k = 0; k < FMU_NUE; k++) {
        int j = FMU_UE_FUN[k];
        if (FMU_UE_TERM[k] && crossed(c->g_prev[j], g[j], (double)FMU_UE_DIR[k]))
            c->terminated = 1;
    }
    /* guards are read before any assignment: one crossing fires one transition */
    for (int k = 0; k < FMU_NDE; k++)
        if (fired[k]) { assign(c, k); any = 1; }
    return any;
#else
    (void)c;
    return 0;
#endif
}

/* ---- continuous side ---------------------------------------------------------------- */

/* x' = L⁻¹ r at (t, x); returns 0, or 1 when L is singular */
static int derivatives(unit *c, double *dx) {
    pog_rhs(c->t, c->x, c->u, c->p, c->w, dx);
    pog_L(c->t, c->x, c->u, c->p, c->w, c->lv);
    if (FMU_L_DIAG) {
        for (int k = 0; k < POG_NL; k++) {
            if (c->lv[k] == 0.0) return 1;
            dx[FMU_LR[k]] /= c->lv[k];
        }
        return 0;
    }
    memset(c->lab, 0, sizeof(double) * (size_t)FMU_LLD * POG_N);
    for (int k = 0; k < POG_NL; k++) c->lab[FMU_LLPOS[k]] += c->lv[k];
    if (band_factor(c->lab, c->lpiv, POG_N, FMU_LKL, FMU_LKU)) return 1;
    for (int i = 0; i < POG_N; i++) c->ltmp[FMU_LIPERM[i]] = dx[i];
    band_solve(c->lab, c->lpiv, c->ltmp, POG_N, FMU_LKL, FMU_LKU);
    for (int i = 0; i < POG_N; i++) dx[i] = c->ltmp[FMU_LIPERM[i]];
    return 0;
}

static void start_values(unit *c) {
    memcpy(c->x, FMU_X0, sizeof c->x);
    memcpy(c->u, FMU_U0, sizeof c->u);
    memcpy(c->p, FMU_P0, sizeof c->p);
    memcpy(c->w, FMU_W0, sizeof c->w);
    c->t = c->t_start = 0.0;
    c->sk = 0;
    c->h = 0.0;
    c->terminated = 0;
    c->rtol = FMU_RTOL;
    c->atol = FMU_ATOL;
    memset(c->stats, 0, sizeof c->stats);
}

/* ---- common functions --------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return "default"; }
const char *fmi2GetVersion(void) { return "2.0"; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[]) {
    (void)n; (void)categories;
    ((unit *)comp)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)location; (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    unit *c = (unit *)functions->allocateMemory(1, sizeof(unit));
    if (!c) return NULL;
    memset(c, 0, sizeof *c);
    memcpy((void *)&c->cb, functions, sizeof c->cb);
    snprintf(c->name, sizeof c->name, "%s", instanceName ? instanceName : "pog");
    c->type = fmuType;
    c->logging = loggingOn;
    if (guid && strcmp(guid, FMU_GUID) != 0) {
        say(c, fmi2Error, "logStatusError", "fmi2Instantiate: GUID %s is not this unit's %s",
            guid, FMU_GUID);
        functions->freeMemory(c);
        return NULL;
    }
    if ((fmuType == fmi2ModelExchange && !FMU_HAS_ME) ||
        (fmuType == fmi2CoSimulation && !FMU_HAS_CS)) {
        say(c, fmi2Error, "logStatusError", "fmi2Instantiate: this unit is not built for %s",
            fmuType == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation");
        functions->freeMemory(c);
        return NULL;
    }
    start_values(c);
    c->mode = MODE_INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    unit *c = (unit *)comp;
    if (c) c->cb.freeMemory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tolDefined, fmi2Real tol,
                               fmi2Real startTime, fmi2Boolean stopDefined, fmi2Real stop) {
    unit *c = (unit *)comp;
    (void)stopDefined; (void)stop;
    if (c->mode != MODE_INSTANTIATED)
        return fail(c, "fmi2SetupExperiment", "called after initialization");
    c->t = c->t_start = startTime;
    if (tolDefined && tol > 0) c->rtol = tol;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    unit *c = (unit *)comp;
    if (c->mode != MODE_INSTANTIATED)
        return fail(c, "fmi2EnterInitializationMode", "not after fmi2Instantiate");
    c->mode = MODE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    unit *c = (unit *)comp;
    if (c->mode != MODE_INIT)
        return fail(c, "fmi2ExitInitializationMode", "not in initialization mode");
    /* the discrete values at the start: the blocks' initial values, then every scheduled
       assignment at or before the start time */
    c->sk = 0;
    while (c->sk < FMU_NS && FMU_SCH_T[c->sk] <= c->t_start) {
        for (int j = FMU_SCH_OFF[c->sk]; j < FMU_SCH_OFF[c->sk + 1]; j++)
            c->w[FMU_SCH_I[j]] = FMU_SCH_V[j];
        c->sk++;
    }
    indicators(c, c->g_prev);
    c->mode = c->type == fmi2ModelExchange ? MODE_EVENT : MODE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    ((unit *)comp)->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    unit *c = (unit *)comp;
    start_values(c);
    c->mode = MODE_INSTANTIATED;
    return fmi2OK;
}

/* the value of the variable with reference r (value references: fmu_data.h) */
static int get_one(unit *c, fmi2ValueReference r, double *v) {
    if (r < FMU_VR_DER) { *v = c->x[r]; return 0; }
    if (r < FMU_VR_U) {
        double dx[FMU_MAX1(POG_N)];
        if (derivatives(c, dx)) return 2;
        *v = dx[r - FMU_VR_DER];
        return 0;
    }
    if (r < FMU_VR_Y) { *v = c->u[r - FMU_VR_U]; return 0; }
    if (r < FMU_VR_P) {
        double y[FMU_MAX1(POG_NY)];
        pog_out(c->t, c->x, c->u, c->p, c->w, y);
        *v = y[r - FMU_VR_Y];
        return 0;
    }
    if (r < FMU_VR_W) { *v = c->p[r - FMU_VR_P]; return 0; }
    if (r < FMU_VR_END) { *v = c->w[FMU_WLOC[r - FMU_VR_W]]; return 0; }
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    unit *c = (unit *)comp;
    for (size_t i = 0; i < nvr; i++) {
        int e = get_one(c, vr[i], &value[i]);
        if (e == 1) return fail(c, "fmi2GetReal", "unknown value reference");
        if (e == 2) return fail(c, "fmi2GetReal", "the energy matrix L is singular");
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    unit *c = (unit *)comp;
    for (size_t i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r < FMU_VR_DER) c->x[r] = value[i];
        else if (r >= FMU_VR_U && r < FMU_VR_Y) c->u[r - FMU_VR_U] = value[i];
        else if (r >= FMU_VR_P && r < FMU_VR_W) c->p[r - FMU_VR_P] = value[i];
        else return fail(c, "fmi2SetReal", "the variable cannot be set");
    }
    return fmi2OK;
}

#define POG_NO_VALUES(fn, T)                                                              \
    fmi2Status fn(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, T v[]) {   \
        (void)vr; (void)v;                                                                \
        return nvr ? fail((unit *)comp, #fn, "the unit has no such variables") : fmi2OK;  \
    }
POG_NO_VALUES(fmi2GetInteger, fmi2Integer)
POG_NO_VALUES(fmi2GetBoolean, fmi2Boolean)
POG_NO_VALUES(fmi2GetString, fmi2String)
POG_NO_VALUES(fmi2SetInteger, const fmi2Integer)
POG_NO_VALUES(fmi2SetBoolean, const fmi2Boolean)
POG_NO_VALUES(fmi2SetString, const fmi2String)
#undef POG_NO_VALUES

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s; return fail((unit *)c, "fmi2GetFMUstate", "not supported");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s; return fail((unit *)c, "fmi2SetFMUstate", "not supported");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s; return fail((unit *)c, "fmi2FreeFMUstate", "not supported");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; return fail((unit *)c, "fmi2SerializedFMUstateSize", "not supported");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; return fail((unit *)c, "fmi2SerializeFMUstate", "not supported");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)s; (void)b; (void)n;
    return fail((unit *)c, "fmi2DeSerializeFMUstate", "not supported");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference k[], size_t nk,
                                        const fmi2Real dk[], fmi2Real du[]) {
    (void)u; (void)nu; (void)k; (void)nk; (void)dk; (void)du;
    return fail((unit *)c, "fmi2GetDirectionalDerivative", "not supported");
}

/* ---- Model Exchange ----------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component comp) {
    ((unit *)comp)->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info) {
    unit *c = (unit *)comp;
    if (c->mode != MODE_EVENT) return fail(c, "fmi2NewDiscreteStates", "not in event mode");
    fire_block_events(c);
    apply_schedule(c, c->t);
    indicators(c, c->g_prev);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = c->terminated ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = c->sk < FMU_NS ? fmi2True : fmi2False;
    info->nextEventTime = c->sk < FMU_NS ? FMU_SCH_T[c->sk] : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp) {
    unit *c = (unit *)comp;
    indicators(c, c->g_prev);
    c->mode = MODE_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp, fmi2Boolean noPrior,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminate) {
    unit *c = (unit *)comp;
    (void)noPrior;
    /* a crossing the integrator stepped over without locating it is still fired */
    *enterEventMode = fmi2False;
#if POG_NEV > 0
    {
        double g[POG_NEV];
        indicators(c, g);
        for (int k = 0; k < FMU_NDE; k++) {
            int j = FMU_DE_FUN[k];
            if (guard_holds(c, k) && crossed(c->g_prev[j], g[j], (double)FMU_DE_DIR[k]))
                *enterEventMode = fmi2True;
        }
        for (int k = 0; k < FMU_NUE; k++) {
            int j = FMU_UE_FUN[k];
            if (FMU_UE_TERM[k] && crossed(c->g_prev[j], g[j], (double)FMU_UE_DIR[k]))
                *enterEventMode = fmi2True;
        }
        if (!*enterEventMode) memcpy(c->g_prev, g, sizeof g);
    }
#endif
    *terminate = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time) {
    ((unit *)comp)->t = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx) {
    unit *c = (unit *)comp;
    if (nx != (size_t)POG_N) return fail(c, "fmi2SetContinuousStates", "wrong number of states");
    if (nx) memcpy(c->x, x, sizeof(double) * nx);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real dx[], size_t nx) {
    unit *c = (unit *)comp;
    if (nx != (size_t)POG_N) return fail(c, "fmi2GetDerivatives", "wrong number of states");
    if (!nx) return fmi2OK;
    if (derivatives(c, dx)) return fail(c, "fmi2GetDerivatives", "the energy matrix L is singular");
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real g[], size_t ni) {
    unit *c = (unit *)comp;
    if (ni != (size_t)POG_NEV)
        return fail(c, "fmi2GetEventIndicators", "wrong number of event indicators");
    if (ni) indicators(c, g);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx) {
    unit *c = (unit *)comp;
    if (nx != (size_t)POG_N) return fail(c, "fmi2GetContinuousStates", "wrong number of states");
    if (nx) memcpy(x, c->x, sizeof(double) * nx);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real xn[], size_t nx) {
    (void)comp;
    for (size_t i = 0; i < nx; i++) xn[i] = 1.0;
    return fmi2OK;
}

/* ---- Co-Simulation ------------------------------------------------------------------ */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    return nvr ? fail((unit *)c, "fmi2SetRealInputDerivatives", "not supported") : fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    return nvr ? fail((unit *)c, "fmi2GetRealOutputDerivatives", "not supported") : fmi2OK;
}

/* the kernel's event masks: function j is watched in the direction of the block events
   on it whose guards hold (0: either, when they differ) */
static void event_masks(unit *c, double *evdir, int *evact) {
    for (int j = 0; j < FMU_MAX1(POG_NEV); j++) { evdir[j] = 0.0; evact[j] = 0; }
    for (int k = 0; k < FMU_NDE; k++) {
        if (!guard_holds(c, k)) continue;
        int j = FMU_DE_FUN[k];
        if (!evact[j]) { evact[j] = 1; evdir[j] = FMU_DE_DIR[k]; }
        else if (evdir[j] != FMU_DE_DIR[k]) evdir[j] = 0.0;
    }
    /* the run's zero crossings: only a terminal one needs the integration to stop */
    for (int k = 0; k < FMU_NUE; k++)
        if (FMU_UE_TERM[k]) { evact[FMU_UE_FUN[k]] = 1; evdir[FMU_UE_FUN[k]] = FMU_UE_DIR[k]; }
}

static const char *rodas_failure(int status) {
    switch (status) {
    case -1: return "step size too small";
    case -2: return "the matrix L/(h gamma) - dr/dx is repeatedly singular";
    case -3: return "evaluation budget spent";
    case -4: return "out of memory";
    default: return "the solver failed";
    }
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t0, fmi2Real dt, fmi2Boolean noPrior) {
    unit *c = (unit *)comp;
    (void)noPrior;
    if (c->mode != MODE_STEP) return fail(c, "fmi2DoStep", "not initialized");
    if (c->terminated) return fail(c, "fmi2DoStep", "the run has ended at a terminal event");
    if (!(dt > 0)) return fail(c, "fmi2DoStep", "the communication step size must be > 0");
    const double t1 = t0 + dt;
    c->t = t0;
    if (POG_N == 0) {
        apply_schedule(c, t1);
        c->t = t1;
        return fmi2OK;
    }
    int iopt[12] = {FMU_KL, FMU_KU, 0, FMU_NONAUTO, FMU_JAC_CONST, FMU_L_FROZEN, FMU_L_DIAG,
                    2000, 1, (FMU_NDE || FMU_NUE) ? POG_NEV : 0, FMU_LKL, FMU_LKU};
    double dopt[5] = {c->rtol, c->atol, c->atol, 10.0 * dt > FMU_HMAX ? FMU_HMAX : 10.0 * dt,
                      1e300};
    double evdir[FMU_MAX1(POG_NEV)], evout[2], Tout[1], Zout[FMU_MAX1(POG_N)];
    double xbuf[FMU_MAX1(POG_N)], gbuf[1], grid[1];
    int evact[FMU_MAX1(POG_NEV)], count, gidx;
    double tio[2];
    double t = t0;
    int events = 0;
    while (t < t1) {
        double t_next = (c->sk < FMU_NS && FMU_SCH_T[c->sk] < t1) ? FMU_SCH_T[c->sk] : t1;
        if (t_next > t) {
            event_masks(c, evdir, evact);
            tio[0] = t; tio[1] = c->h;
            grid[0] = t_next; count = 0; gidx = 0;
            int status = pog_rodas(t_next, tio, c->x, c->u, c->w, NULL, NULL, xbuf, gbuf, 0,
                                   c->p, iopt, dopt, FMU_IPERM, FMU_JPOS, FMU_LPOS, FMU_LR,
                                   FMU_LC, evdir, evact, grid, 1, &gidx, Tout, Zout, 1,
                                   &count, c->stats, evout, FMU_LIPERM, FMU_LLPOS, FMU_SPL);
            t = tio[0];
            c->h = tio[1];
            c->t = t;
            if (status == 3) continue;
            if (status < 0) {
                say(c, fmi2Error, "logStatusError", "fmi2DoStep: solver rodas: %s at t = %g s",
                    rodas_failure(status), t);
                c->mode = MODE_ERROR;
                return fmi2Error;
            }
            if (status == 1) {
                /* a block event at t: the events on the function that fired, whose guards
                   hold, assign their values */
                int j = (int)evout[1];
                int fired[FMU_MAX1(FMU_NDE)];
                for (int k = 0; k < FMU_NUE; k++) {
                    if (FMU_UE_FUN[k] == j && FMU_UE_TERM[k]) {
                        c->terminated = 1;
                        say(c, fmi2OK, "logEvents", "terminal event at t = %.17g s", t);
                        return fmi2Discard;
                    }
                }
                for (int k = 0; k < FMU_NDE; k++)
                    fired[k] = FMU_DE_FUN[k] == j && guard_holds(c, k);
                for (int k = 0; k < FMU_NDE; k++) if (fired[k]) assign(c, k);
                if (++events > 100000) return fail(c, "fmi2DoStep", "event storm");
                continue;
            }
        }
        t = t_next;
        c->t = t;
        apply_schedule(c, t);
    }
    c->t = t1;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail((unit *)c, "fmi2CancelStep", "steps are not asynchronous");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)s; (void)v; return fail((unit *)c, "fmi2GetStatus", "steps are not asynchronous");
}
fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *v) {
    unit *c = (unit *)comp;
    if (s == fmi2LastSuccessfulTime) { *v = c->t; return fmi2OK; }
    return fail(c, "fmi2GetRealStatus", "no such status");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)s; (void)v; return fail((unit *)c, "fmi2GetIntegerStatus", "no such status");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *v) {
    unit *c = (unit *)comp;
    if (s == fmi2Terminated) { *v = c->terminated || c->mode == MODE_TERMINATED; return fmi2OK; }
    return fail(c, "fmi2GetBooleanStatus", "no such status");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)s; (void)v; return fail((unit *)c, "fmi2GetStringStatus", "no such status");
}
