/* PiezoLeg: a piezo-driven rotational mass-spring-damper leg joint
 * (Edamana & Oldham, Section V).  See readme.md for the equations. */
#ifndef PIEZOLEG_CONFIG_H
#define PIEZOLEG_CONFIG_H

#include <stdbool.h>
#include "lti.h"

#define MODEL_IDENTIFIER PiezoLeg
#define INSTANTIATION_TOKEN "{5d1f2a64-6c0e-4b7e-9a43-0f2d7c1e9b10}"

/* The accessors model.c implements; the shared glue supplies the rest (instance.c). */
#define GET_REAL
#define SET_REAL
#define GET_INTEGER
#define GET_BOOLEAN
#define SET_BOOLEAN

/* Also a model-exchange FMU (fmi2.c): the state x = (theta, omega) is continuous. */
#define MODEL_EXCHANGE
#define NUMBER_OF_STATES 2

typedef enum {
    vr_time = 0,
    vr_u = 1,
    vr_w = 2,
    vr_theta = 3,
    vr_omega = 4,
    vr_V = 5,
    vr_switches = 6,
    vr_E_act = 7,
    vr_V_on = 8,
    vr_C_act = 9,
    vr_theta0 = 10,
    vr_omega0 = 11,
    vr_Ac11 = 12,
    vr_Ac12 = 13,
    vr_Ac21 = 14,
    vr_Ac22 = 15,
    vr_Bc1 = 16,
    vr_Bc2 = 17,
    vr_der_theta = 18, /* der(theta) and der(omega): the derivatives model exchange integrates */
    vr_der_omega = 19
} ValueReference;

typedef struct {
    /* inputs */
    bool u;       /* ON/OFF command */
    double w;     /* disturbance voltage [V] */
    /* parameters */
    double V_on, C_act, theta0, omega0;
    double Ac[2][2]; /* continuous state matrix [1/s, ...] */
    double Bc[2];    /* continuous input matrix per volt */
    /* state and counters */
    double x[2];     /* theta [rad], omega [rad/s] */
    bool u_prev;     /* command held over the previous step */
    int switches;    /* OFF-to-ON transitions so far */
    double E_act;    /* cumulative charging energy [J] */
    LtiCache cache;
} ModelData;

#endif
