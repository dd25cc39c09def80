/* The FMI 2.0 interface of a bgc model: Model Exchange and Co-Simulation in one shared object.
 *
 * The model is the generated model.c (bgc_model.h): states x, parameters p, inputs u, outputs y.
 * The value references of the Real variables (modelDescription.xml, written by bgc/backend_c/fmu.py)
 * are positions in one layout:
 *
 *     [0, n)                 the states x
 *     [n, 2n)                their derivatives der(x)
 *     [2n, 2n + np)          the parameters p, in the order of the C array
 *     [2n + np, ... + nu)    the inputs u
 *     [... , ... + ny)       the outputs y
 *
 * A parameter whose default is a number (bgc_fmu_literal[i] = 1, or 2 when only start values read it) is an FMI `parameter` that the
 * importer may set; the others (`calculatedParameter`) are recomputed from them with
 * bgc_param_eval after every change.  The states start at bgc_initial(p) (their start values are
 * parameters: `tank.q0`).  The model has no events: no event indicators, no discrete states.
 *
 * Co-Simulation integrates with CVODE (BDF, Newton, dense LU, the model's analytic Jacobian when it
 * has one) over each communication step, the inputs held at the values set before the step.  A
 * change of a parameter or an input between steps restarts the integrator (CVodeReInit). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cvodes/cvodes.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "fmi2Functions.h"
#include "bgc_model.h"
#include "bgc_fmu_config.h"

/* bgc_fmu_config.h (written per model by fmu.py): BGC_FMU_GUID, BGC_FMU_RTOL and BGC_FMU_ATOL (the
 * experiment's tolerances, CVODE's in Co-Simulation), and these arrays, each padded with one 0 */
/* per parameter: 0 calculated from others, 1 tunable, 2 a start value (set before initialisation) */
static const int bgc_fmu_literal[] = BGC_FMU_LITERAL;
static const double bgc_fmu_input_start[] = BGC_FMU_INPUT_START; /* per input: its start value */

enum { ST_INSTANTIATED, ST_INIT, ST_EVENT, ST_CONTINUOUS, ST_STEP, ST_TERMINATED, ST_ERROR };

typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    fmi2Type type;
    int logging;
    int mode;
    double t, start_time, stop_time, rtol;
    int n, np, nu, ny;
    double *x, *dx, *p, *u, *y, *work;
    int *fixed;              /* bgc_param_eval's mask: the literal parameters */
    int fresh;               /* dx and y are those of the current t, x, p, u */
    /* Co-Simulation */
    SUNContext ctx;
    void *mem;
    N_Vector yv;
    SUNMatrix A;
    SUNLinearSolver LS;
    int restart;             /* CVODE must be (re)initialised at t before the next step */
    int eval_failed;
} bgc_fmu;

static void say(bgc_fmu *m, fmi2Status status, const char *category, const char *fmt, ...) {
    if (!m || !m->cb.logger) return;
    if (status == fmi2OK && !m->logging) return;
    char text[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    m->cb.logger(m->cb.componentEnvironment, m->name, status, category, "%s", text);
}

static void *alloc(bgc_fmu *m, size_t count, size_t size) {
    if (count == 0) count = 1;
    return m->cb.allocateMemory ? m->cb.allocateMemory(count, size) : calloc(count, size);
}

static void release(bgc_fmu *m, void *ptr) {
    if (!ptr) return;
    if (m->cb.freeMemory) m->cb.freeMemory(ptr);
    else free(ptr);
}

/* ---- the model's values ------------------------------------------------------------------------ */

static void defaults(bgc_fmu *m) {
    int none[m->np + 1];
    memset(none, 0, sizeof none);
    bgc_param_eval(m->p, none);
    for (int i = 0; i < m->np; i++) m->fixed[i] = bgc_fmu_literal[i] != 0;
    for (int i = 0; i < m->nu; i++) m->u[i] = bgc_fmu_input_start[i];
    for (int i = 0; i < bgc_n_work(); i++) m->work[i] = 0.0;
    bgc_initial(m->p, m->x);
    m->fresh = 0;
}

/* dx and y at the current point; 0, or nonzero (and a logged error) when the equations fail. */
static int evaluate(bgc_fmu *m) {
    if (m->fresh) return 0;
    int code = bgc_eval(m->t, m->x, m->p, m->u, m->dx, m->y, m->work);
    if (code != 0) {
        say(m, fmi2Error, "logStatusError", "the model equations could not be evaluated at t = %g "
            "(algebraic loop %d did not converge)", m->t, code);
        return code;
    }
    m->fresh = 1;
    return 0;
}

static int not_in(bgc_fmu *m, const char *fn, int allowed) {
    if (!m) return 1;
    if (allowed & (1 << m->mode)) return 0;
    say(m, fmi2Error, "logStatusError", "%s is not allowed in this state of the FMU", fn);
    return 1;
}
#define IN(...) bgc_in_mask(__VA_ARGS__, -1)
static int bgc_in_mask(int first, ...) {
    int mask = 0;
    va_list ap;
    va_start(ap, first);
    for (int s = first; s >= 0; s = va_arg(ap, int)) mask |= 1 << s;
    va_end(ap);
    return mask;
}

/* ---- CVODE for Co-Simulation ------------------------------------------------------------------- */

static int cs_rhs(sunrealtype t, N_Vector y, N_Vector ydot, void *data) {
    bgc_fmu *m = (bgc_fmu *)data;
    double *dx = NV_DATA_S(ydot);
    if (bgc_eval(t, NV_DATA_S(y), m->p, m->u, dx, NULL, m->work) != 0) { m->eval_failed = 1; return 1; }
    for (int i = 0; i < m->n; i++) if (!isfinite(dx[i])) return 1;
    return 0;
}

static int cs_jac(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void *data, N_Vector t1, N_Vector t2,
                  N_Vector t3) {
    (void)fy; (void)t1; (void)t2; (void)t3;
    bgc_fmu *m = (bgc_fmu *)data;
    double *a = SM_DATA_D(J);
    memset(a, 0, sizeof(double) * (size_t)m->n * (size_t)m->n);
    if (bgc_jac(t, NV_DATA_S(y), m->p, m->u, a, m->work) != 0) return 1;
    for (long i = 0; i < (long)m->n * m->n; i++) if (!isfinite(a[i])) return 1;
    return 0;
}

static void cs_free(bgc_fmu *m) {
    if (m->LS) SUNLinSolFree(m->LS);
    if (m->A) SUNMatDestroy(m->A);
    if (m->yv) N_VDestroy(m->yv);
    if (m->mem) CVodeFree(&m->mem);
    if (m->ctx) SUNContext_Free(&m->ctx);
    m->LS = NULL; m->A = NULL; m->yv = NULL; m->mem = NULL; m->ctx = NULL;
}

/* CVODE at (t, x): created on the first step, re-initialised after a change of p or u. */
static int cs_start(bgc_fmu *m) {
    if (!m->mem) {
        if (SUNContext_Create(NULL, &m->ctx) != 0) return -1;
        m->yv = N_VNew_Serial(m->n, m->ctx);
        memcpy(NV_DATA_S(m->yv), m->x, sizeof(double) * (size_t)m->n);
        m->mem = CVodeCreate(CV_BDF, m->ctx);
        if (!m->yv || !m->mem) return -1;
        int flag = CVodeInit(m->mem, cs_rhs, m->t, m->yv);
        if (flag < 0) return flag;
        CVodeSetUserData(m->mem, m);
        CVodeSStolerances(m->mem, m->rtol, BGC_FMU_ATOL);
        m->A = SUNDenseMatrix(m->n, m->n, m->ctx);
        m->LS = SUNLinSol_Dense(m->yv, m->A, m->ctx);
        if ((flag = CVodeSetLinearSolver(m->mem, m->LS, m->A)) < 0) return flag;
        if (bgc_has_jacobian()) CVodeSetJacFn(m->mem, cs_jac);
        CVodeSetMaxNumSteps(m->mem, 1000000);
    } else {
        memcpy(NV_DATA_S(m->yv), m->x, sizeof(double) * (size_t)m->n);
        int flag = CVodeReInit(m->mem, m->t, m->yv);
        if (flag < 0) return flag;
    }
    m->restart = 0;
    return 0;
}

/* ---- common functions ----------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories; (void)categories;
    bgc_fmu *m = (bgc_fmu *)c;
    if (!m) return fmi2Error;
    m->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation; (void)visible;
    if (!functions || !instanceName || !fmuGUID) return NULL;
    bgc_fmu probe = {0};
    probe.cb = *functions;
    probe.name = (char *)instanceName;
    if (strcmp(fmuGUID, BGC_FMU_GUID) != 0) {
        say(&probe, fmi2Error, "logStatusError", "wrong GUID %s: this FMU is %s", fmuGUID, BGC_FMU_GUID);
        return NULL;
    }
    bgc_fmu *m = alloc(&probe, 1, sizeof *m);
    if (!m) return NULL;
    memset(m, 0, sizeof *m);
    m->cb = *functions;
    m->type = fmuType;
    m->logging = loggingOn ? 1 : 0;
    m->name = alloc(m, strlen(instanceName) + 1, 1);
    if (m->name) strcpy(m->name, instanceName);
    m->n = bgc_n_states(); m->np = bgc_n_params(); m->nu = bgc_n_inputs(); m->ny = bgc_n_outputs();
    m->x = alloc(m, (size_t)m->n, sizeof(double));
    m->dx = alloc(m, (size_t)m->n, sizeof(double));
    m->p = alloc(m, (size_t)m->np, sizeof(double));
    m->u = alloc(m, (size_t)m->nu, sizeof(double));
    m->y = alloc(m, (size_t)m->ny, sizeof(double));
    m->work = alloc(m, (size_t)bgc_n_work(), sizeof(double));
    m->fixed = alloc(m, (size_t)m->np, sizeof(int));
    if (!m->name || !m->x || !m->dx || !m->p || !m->u || !m->y || !m->work || !m->fixed) {
        fmi2FreeInstance(m);
        return NULL;
    }
    m->rtol = BGC_FMU_RTOL;
    m->mode = ST_INSTANTIATED;
    defaults(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (!m) return;
    cs_free(m);
    release(m, m->x); release(m, m->dx); release(m, m->p); release(m, m->u); release(m, m->y);
    release(m, m->work); release(m, m->fixed); release(m, m->name);
    release(m, m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2SetupExperiment", IN(ST_INSTANTIATED))) return fmi2Error;
    if (toleranceDefined && tolerance > 0 && tolerance < 1) m->rtol = tolerance;
    m->start_time = m->t = startTime;
    m->stop_time = stopTimeDefined ? stopTime : INFINITY;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2EnterInitializationMode", IN(ST_INSTANTIATED))) return fmi2Error;
    m->mode = ST_INIT;
    bgc_param_eval(m->p, m->fixed);
    bgc_initial(m->p, m->x);
    m->fresh = 0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2ExitInitializationMode", IN(ST_INIT))) return fmi2Error;
    bgc_param_eval(m->p, m->fixed);
    bgc_initial(m->p, m->x);
    m->fresh = 0;
    if (evaluate(m) != 0) { m->mode = ST_ERROR; return fmi2Error; }
    m->mode = m->type == fmi2ModelExchange ? ST_EVENT : ST_STEP;
    m->restart = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2Terminate", IN(ST_EVENT, ST_CONTINUOUS, ST_STEP, ST_ERROR))) return fmi2Error;
    m->mode = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (!m) return fmi2Error;
    cs_free(m);
    m->mode = ST_INSTANTIATED;
    m->t = m->start_time = 0.0;
    m->rtol = BGC_FMU_RTOL;
    defaults(m);
    return fmi2OK;
}

/* ---- variables ------------------------------------------------------------------------------------ */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2GetReal", IN(ST_INSTANTIATED, ST_INIT, ST_EVENT, ST_CONTINUOUS, ST_STEP, ST_TERMINATED, ST_ERROR)))
        return fmi2Error;
    if (m->mode == ST_INSTANTIATED || m->mode == ST_INIT) {
        bgc_param_eval(m->p, m->fixed);
        bgc_initial(m->p, m->x);
        m->fresh = 0;
    }
    int need = 0;
    for (size_t k = 0; k < nvr; k++) {
        unsigned r = vr[k];
        if ((r >= (unsigned)m->n && r < (unsigned)(2 * m->n)) || r >= (unsigned)(2 * m->n + m->np + m->nu)) need = 1;
    }
    if (need && evaluate(m) != 0) return fmi2Error;
    unsigned n = (unsigned)m->n, np = (unsigned)m->np, nu = (unsigned)m->nu, ny = (unsigned)m->ny;
    for (size_t k = 0; k < nvr; k++) {
        unsigned r = vr[k];
        if (r < n) value[k] = m->x[r];
        else if (r < 2 * n) value[k] = m->dx[r - n];
        else if (r < 2 * n + np) value[k] = m->p[r - 2 * n];
        else if (r < 2 * n + np + nu) value[k] = m->u[r - 2 * n - np];
        else if (r < 2 * n + np + nu + ny) value[k] = m->y[r - 2 * n - np - nu];
        else {
            say(m, fmi2Error, "logStatusError", "fmi2GetReal: no variable with value reference %u", r);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2SetReal", IN(ST_INSTANTIATED, ST_INIT, ST_EVENT, ST_CONTINUOUS, ST_STEP))) return fmi2Error;
    unsigned n = (unsigned)m->n, np = (unsigned)m->np, nu = (unsigned)m->nu;
    int params = 0, changed = 0;
    for (size_t k = 0; k < nvr; k++) {
        unsigned r = vr[k];
        if (r >= 2 * n && r < 2 * n + np && bgc_fmu_literal[r - 2 * n]) {
            if (bgc_fmu_literal[r - 2 * n] == 2 && m->mode != ST_INSTANTIATED && m->mode != ST_INIT) {
                say(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u is a start value "
                    "(variability fixed): it is set before initialisation", r);
                return fmi2Error;
            }
            if (m->mode == ST_CONTINUOUS) {
                say(m, fmi2Error, "logStatusError", "fmi2SetReal: a parameter changes in event mode, "
                    "not in continuous-time mode");
                return fmi2Error;
            }
            changed |= m->p[r - 2 * n] != value[k];
            m->p[r - 2 * n] = value[k];
            params = 1;
        } else if (r >= 2 * n + np && r < 2 * n + np + nu) {
            changed |= m->u[r - 2 * n - np] != value[k];
            m->u[r - 2 * n - np] = value[k];
        } else {
            say(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u is not a parameter or an "
                "input (states are set with fmi2SetContinuousStates; outputs, derivatives and "
                "calculated parameters are computed)", r);
            return fmi2Error;
        }
    }
    if (params) bgc_param_eval(m->p, m->fixed);
    if (changed) {              /* the right-hand side changed: CVODE restarts at the next step */
        m->fresh = 0;
        m->restart = 1;
    }
    return fmi2OK;
}

static fmi2Status no_variables(fmi2Component c, size_t nvr, const char *fn) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (!m) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    say(m, fmi2Error, "logStatusError", "%s: the model has no variables of this type", fn);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)vr; (void)value;
    return no_variables(c, nvr, "fmi2GetInteger");
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)vr; (void)value;
    return no_variables(c, nvr, "fmi2GetBoolean");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr; (void)value;
    return no_variables(c, nvr, "fmi2GetString");
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)vr; (void)value;
    return no_variables(c, nvr, "fmi2SetInteger");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)vr; (void)value;
    return no_variables(c, nvr, "fmi2SetBoolean");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr; (void)value;
    return no_variables(c, nvr, "fmi2SetString");
}

/* ---- what the capability flags say this FMU does not do ------------------------------------------ */

static fmi2Status unsupported(fmi2Component c, const char *fn) {
    say((bgc_fmu *)c, fmi2Error, "logStatusError", "%s is not supported by this FMU (see its capability flags)", fn);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s; (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    (void)s; (void)b; (void)size;
    return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s) {
    (void)s; (void)b; (void)size;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dz[],
                                        fmi2Real du[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dz; (void)du;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* ---- Model Exchange ------------------------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2EnterEventMode", IN(ST_EVENT, ST_CONTINUOUS))) return fmi2Error;
    m->mode = ST_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2NewDiscreteStates", IN(ST_EVENT))) return fmi2Error;
    info->newDiscreteStatesNeeded = fmi2False;      /* a bond graph of bgc has no discrete states */
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2EnterContinuousTimeMode", IN(ST_EVENT))) return fmi2Error;
    m->mode = ST_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2CompletedIntegratorStep", IN(ST_CONTINUOUS))) return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2SetTime", IN(ST_EVENT, ST_CONTINUOUS))) return fmi2Error;
    m->t = time;
    m->fresh = 0;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2SetContinuousStates", IN(ST_EVENT, ST_CONTINUOUS))) return fmi2Error;
    if (nx != (size_t)m->n) return unsupported(c, "fmi2SetContinuousStates with a wrong number of states");
    memcpy(m->x, x, sizeof(double) * nx);
    m->fresh = 0;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2GetDerivatives", IN(ST_INIT, ST_EVENT, ST_CONTINUOUS, ST_TERMINATED, ST_ERROR)))
        return fmi2Error;
    if (nx != (size_t)m->n) return unsupported(c, "fmi2GetDerivatives with a wrong number of states");
    if (m->mode == ST_INIT) { bgc_param_eval(m->p, m->fixed); bgc_initial(m->p, m->x); m->fresh = 0; }
    if (evaluate(m) != 0) return fmi2Error;
    memcpy(derivatives, m->dx, sizeof(double) * nx);
    for (size_t i = 0; i < nx; i++) {
        if (!isfinite(derivatives[i])) {
            say(m, fmi2Error, "logStatusError", "der(state %zu) is not finite at t = %g", i, m->t);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    return ni == 0 ? fmi2OK : unsupported(c, "fmi2GetEventIndicators (the model has none)");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2GetContinuousStates", IN(ST_INIT, ST_EVENT, ST_CONTINUOUS, ST_TERMINATED, ST_ERROR)))
        return fmi2Error;
    if (nx != (size_t)m->n) return unsupported(c, "fmi2GetContinuousStates with a wrong number of states");
    if (m->mode == ST_INIT) { bgc_param_eval(m->p, m->fixed); bgc_initial(m->p, m->x); }
    memcpy(x, m->x, sizeof(double) * nx);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (!m) return fmi2Error;
    /* importers with CVODE or DASSL use abstol = rtol * nominal: this makes theirs the model's atol */
    for (size_t i = 0; i < nx; i++) x_nominal[i] = BGC_FMU_ATOL / BGC_FMU_RTOL;
    return fmi2OK;
}

/* ---- Co-Simulation -------------------------------------------------------------------------------- */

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

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    bgc_fmu *m = (bgc_fmu *)c;
    if (not_in(m, "fmi2DoStep", IN(ST_STEP))) return fmi2Error;
    if (communicationStepSize <= 0) {
        say(m, fmi2Error, "logStatusError", "fmi2DoStep: the step size must be positive, got %g",
            communicationStepSize);
        return fmi2Error;
    }
    if (fabs(currentCommunicationPoint - m->t) > 1e-9 * (1.0 + fabs(m->t))) {
        say(m, fmi2Error, "logStatusError", "fmi2DoStep: the FMU is at t = %.17g, not at %.17g", m->t,
            currentCommunicationPoint);
        return fmi2Error;
    }
    double t_end = currentCommunicationPoint + communicationStepSize;
    if (m->n > 0) {
        if (m->restart || !m->mem) {
            int flag = cs_start(m);
            if (flag != 0) {
                say(m, fmi2Error, "logStatusError", "CVODE could not be set up (flag %d)", flag);
                m->mode = ST_ERROR;
                return fmi2Error;
            }
        }
        CVodeSetStopTime(m->mem, t_end);
        sunrealtype reached = m->t;
        m->eval_failed = 0;
        int flag = CVode(m->mem, t_end, m->yv, &reached, CV_NORMAL);
        if (flag < 0) {
            char *name = CVodeGetReturnFlagName(flag);
            say(m, fmi2Error, "logStatusError", "CVODE failed with %s at t = %.9g%s", name ? name : "?", reached,
                m->eval_failed ? " (an algebraic loop of the model did not converge)" : "");
            free(name);
            m->mode = ST_ERROR;
            return fmi2Error;
        }
        memcpy(m->x, NV_DATA_S(m->yv), sizeof(double) * (size_t)m->n);
    }
    m->t = t_end;
    m->fresh = 0;
    if (evaluate(m) != 0) { m->mode = ST_ERROR; return fmi2Error; }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep (fmi2DoStep never returns fmi2Pending)"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus (fmi2DoStep is synchronous)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (!m) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return unsupported(c, "fmi2GetRealStatus of this kind");
    *value = m->t;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    bgc_fmu *m = (bgc_fmu *)c;
    if (!m) return fmi2Error;
    if (s != fmi2Terminated) return unsupported(c, "fmi2GetBooleanStatus of this kind");
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
