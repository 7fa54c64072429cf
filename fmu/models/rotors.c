/* Six rotors of a hexacopter: first-order motor lag towards the commanded speed,
 * held to the speed limits, thrust k_f w^2 and drag torque c_m k_f w^2 (w in rad/s).
 * The lag is integrated exactly over each communication step. A command above
 * rpm_max gives a Warning (once a rotor) and is held to it. discard_at_s >= 0
 * makes doStep return Discard from that time on (for testing a master). */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include "vars.h"

#define N_ROTORS 6
#define RPM_TO_RAD_S (3.14159265358979323846 / 30.0)

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static void outputs(double *r) {
    for (int i = 0; i < N_ROTORS; i++) {
        double w = r[VR_RPM_1 + i] * RPM_TO_RAD_S;
        double f = r[VR_K_F] * w * w;
        r[VR_THRUST_1 + i] = f;
        r[VR_DRAG_TORQUE_1 + i] = r[VR_C_M] * f;
    }
}

typedef struct { int warned[N_ROTORS]; } ModelState; /* the speeds are outputs */

int model_init(double *r, ModelState *x, char *msg, size_t n);
int model_step(double *r, ModelState *x, double t, double h, char *msg, size_t n);

int model_init(double *r, ModelState *x, char *msg, size_t n) {
    (void)x;
    if (r[VR_TAU] <= 0.0 || r[VR_RPM_MIN] < 0.0 || r[VR_RPM_MAX] <= r[VR_RPM_MIN]) {
        snprintf(msg, n, "rotors: tau %g s, rpm_min %g, rpm_max %g: need tau > 0 and "
                 "0 <= rpm_min < rpm_max", r[VR_TAU], r[VR_RPM_MIN], r[VR_RPM_MAX]);
        return 2;
    }
    for (int i = 0; i < N_ROTORS; i++) r[VR_RPM_1 + i] = clamp(r[VR_RPM0], 0.0, r[VR_RPM_MAX]);
    outputs(r);
    return 0;
}

int model_step(double *r, ModelState *x, double t, double h, char *msg, size_t n) {
    int status = 0;
    if (r[VR_DISCARD_AT] >= 0.0 && t + 1e-12 >= r[VR_DISCARD_AT]) {
        snprintf(msg, n, "rotors: discard requested at t = %g s", t);
        return 2;
    }
    if (!(h > 0.0)) {
        snprintf(msg, n, "rotors: step size %g s", h);
        return 3;
    }
    double a = 1.0 - exp(-h / r[VR_TAU]);
    for (int i = 0; i < N_ROTORS; i++) {
        double cmd = r[VR_RPM_CMD_1 + i];
        if (!isfinite(cmd)) {
            snprintf(msg, n, "rotors: command %d is not finite", i + 1);
            return 3;
        }
        /* a stopped motor stays stopped; a running one is held to [rpm_min, rpm_max] */
        double target = cmd <= 0.0 ? 0.0 : clamp(cmd, r[VR_RPM_MIN], r[VR_RPM_MAX]);
        if (cmd > r[VR_RPM_MAX] && !x->warned[i]) { /* once a rotor: a Warning, go on */
            x->warned[i] = 1;
            snprintf(msg, n, "rotors: rotor %d commanded %.0f rpm at t = %g s, held to %.0f",
                     i + 1, cmd, t, r[VR_RPM_MAX]);
            status = 1;
        }
        r[VR_RPM_1 + i] += (target - r[VR_RPM_1 + i]) * a;
    }
    outputs(r);
    return status;
}

#include "fmi2_slave.c"
