/* A cascaded PI autopilot and autothrottle as an FMI co-simulation FMU
 * (FMI 2.0, or FMI 3.0 when compiled with -DFMI3), for rcam-bench's tests.
 *
 * The same controller is written in Python in tests/plugins/fmu_twin.py,
 * expression for expression: the tests fly both and compare.
 *
 * Convention (docs/toolchains.md): inputs named as the contract's
 * measurements and references, outputs dA, dT, dR, TH1, TH2 (increments
 * over trim, rad), the trim of the throttles through the input TH1_trim,
 * gains as parameters. doStep(t, h) computes the increments held from t
 * to t + h from the inputs at t and advances the integrators.
 * The parameter fail_at (default -1: never) makes doStep fail from that
 * time on, for the tests of a failing FMU.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifdef FMI3
#include "fmi3Functions.h"
#else
#include "fmi2Functions.h"
#endif

enum {
    VR_Q, VR_WV, VR_V, VR_VA, VR_CHI, VR_PHI, VR_BETA, VR_P, VR_R,
    VR_VA_REF, VR_E_VERT, VR_E_LAT, VR_CHI_REF, VR_GAMMA_REF, VR_CHI_DOT_REF,
    VR_TH_TRIM,
    VR_K_H, VR_K_GAMMA, VR_K_Q, VR_K_V, VR_K_VI, VR_K_Y, VR_K_CHI, VR_K_PHI, VR_K_P, VR_K_R, VR_FAIL_AT,
    VR_DA, VR_DT, VR_DR, VR_TH1, VR_TH2,
    NVR
};

static const double START[NVR] = {
    0, 0, 80, 80, 0, 0, 0, 0, 0,
    80, 0, 0, 0, 0, 0,
    0.08,
    0.002, 1.5, 0.8, 0.015, 0.0012, 0.0016, 3.0, 2.0, 0.6, 1.2, -1.0,
    0, 0, 0, 0, 0,
};

typedef struct {
    double v[NVR];
    double i_gamma, i_v;
} Instance;

static double clamp(double x, double lo, double hi) { return fmin(fmax(x, lo), hi); }

/* The increments at the inputs now, then the integrators advanced by h. */
static void control(Instance *s, double h) {
    double *v = s->v;
    double G = 9.81, D2R = 0.017453292519943295;
    double V = fmax(v[VR_V], 1.0);
    double gamma = -asin(clamp(v[VR_WV] / V, -1.0, 1.0));
    double gamma_c = clamp(v[VR_GAMMA_REF] - v[VR_K_H] * v[VR_E_VERT],
                           v[VR_GAMMA_REF] - 2.0 * D2R, v[VR_GAMMA_REF] + 2.0 * D2R);
    double e_gamma = gamma - gamma_c;
    double i_gamma = clamp(s->i_gamma + e_gamma * h, -0.5, 0.5);
    double dT = v[VR_K_Q] * v[VR_Q] + v[VR_K_GAMMA] * e_gamma + 0.3 * i_gamma;
    double e_v = v[VR_VA_REF] - v[VR_VA];
    double i_v = clamp(s->i_v + (fabs(e_v) < 1.5 ? e_v : 0.0) * h, -60.0, 60.0);
    double th = clamp(v[VR_K_V] * e_v + v[VR_K_VI] * i_v + 0.5 * gamma_c,
                      0.6 * D2R - v[VR_TH_TRIM], 9.9 * D2R - v[VR_TH_TRIM]);
    double chi_err = atan2(sin(v[VR_CHI] - v[VR_CHI_REF]), cos(v[VR_CHI] - v[VR_CHI_REF]));
    double chi_c_err = chi_err + atan(v[VR_K_Y] * v[VR_E_LAT]);
    double phi_c = clamp(atan(V * v[VR_CHI_DOT_REF] / G) - v[VR_K_CHI] * chi_c_err, -29.0 * D2R, 29.0 * D2R);
    double dA = v[VR_K_PHI] * (v[VR_PHI] - phi_c) + v[VR_K_P] * v[VR_P];
    double r_turn = G * sin(v[VR_PHI]) / V;
    double dR = v[VR_K_R] * (v[VR_R] - r_turn) - 1.0 * v[VR_BETA];
    v[VR_DA] = dA; v[VR_DT] = dT; v[VR_DR] = dR; v[VR_TH1] = th; v[VR_TH2] = th;
    s->i_gamma = i_gamma;
    s->i_v = i_v;
}

static Instance *create(void) {
    Instance *s = calloc(1, sizeof(Instance));
    if (s) memcpy(s->v, START, sizeof START);
    return s;
}

static int get(Instance *s, const unsigned int *vr, size_t n, double *out) {
    for (size_t i = 0; i < n; i++) { if (vr[i] >= NVR) return 3; out[i] = s->v[vr[i]]; }
    return 0;
}

static int set(Instance *s, const unsigned int *vr, size_t n, const double *in) {
    for (size_t i = 0; i < n; i++) { if (vr[i] >= NVR) return 3; s->v[vr[i]] = in[i]; }
    return 0;
}

static int step(Instance *s, double t, double h) {
    if (s->v[VR_FAIL_AT] >= 0.0 && t >= s->v[VR_FAIL_AT] - 1e-9) return 3; /* error */
    control(s, h);
    return 0;
}

#ifndef FMI3
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (type != fmi2CoSimulation) return NULL;
    return create();
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tdef, fmi2Real tol, fmi2Real t0, fmi2Boolean sdef,
                               fmi2Real stop) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Instance *s = c; memcpy(s->v, START, sizeof START); s->i_gamma = s->i_v = 0.0; return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    return get(c, vr, n, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    return set(c, vr, n, value);
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) { return step(c, t, h); }
#else
const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }
fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                         fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean eventMode,
                                         fmi3Boolean earlyReturn, const fmi3ValueReference req[], size_t nreq,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    return create();
}
void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tdef, fmi3Float64 tol, fmi3Float64 t0,
                                       fmi3Boolean sdef, fmi3Float64 stop) { return fmi3OK; }
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) {
    Instance *s = c; memcpy(s->v, START, sizeof START); s->i_gamma = s->i_v = 0.0; return fmi3OK;
}
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 value[],
                          size_t nv) { return get(c, vr, n, value); }
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 value[],
                          size_t nv) { return set(c, vr, n, value); }
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior, fmi3Boolean *event,
                      fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    *event = fmi3False; *terminate = fmi3False; *early = fmi3False; *last = t + h;
    return step(c, t, h);
}
#endif
