/* Typed: the paper's leg joint with its variables in FMI 3.0's other types, for the tests.
 * FMI 3.0 declares the command u as an Enumeration, the disturbance w and the angle theta
 * as Float32, the switch count as UInt64, the drive polarity as Int8 and the state also
 * as a Float64 array x[2]; FMI 2.0 declares the same names as Enumeration/Real/Integer.
 * The FMI 3.0 variables have value references of their own (11 and up), so a call of the
 * wrong type (getFloat64 on theta, say) reaches no variable and fails with the model's
 * error instead of silently working. */
#ifndef TYPED_CONFIG_H
#define TYPED_CONFIG_H

#include <stdbool.h>
#include "lti.h"

#define MODEL_IDENTIFIER Typed
#define INSTANTIATION_TOKEN "{2b9e4c71-8d3a-4f05-b6e2-91c7d0a4f3e8}"

#define GET_REAL
#define SET_REAL
#define GET_INTEGER
#define SET_INTEGER
#define GET_FLOAT32
#define SET_FLOAT32
#define GET_INT64
#define SET_INT64
#define GET_UINT64

typedef enum {
    /* both versions */
    vr_time = 0,
    vr_omega = 4,
    vr_theta0 = 7,
    vr_omega0 = 8,
    /* FMI 2.0 */
    vr2_u = 1,        /* Enumeration (fmi2GetInteger/SetInteger) */
    vr2_w = 2,        /* Real */
    vr2_theta = 3,    /* Real */
    vr2_switches = 5, /* Integer */
    vr2_polarity = 6, /* Integer */
    /* FMI 3.0 */
    vr_x = 9,          /* Float64 array [2], refused by onoff-cosim's check */
    vr3_u = 11,        /* Enumeration (fmi3GetInt64/SetInt64) */
    vr3_w = 12,        /* Float32 */
    vr3_theta = 13,    /* Float32 */
    vr3_switches = 15, /* UInt64 */
    vr3_polarity = 16  /* Int8 */
} ValueReference;

typedef struct {
    long long u;     /* 0 Off, 1 On */
    double w;        /* disturbance [V] */
    long long polarity;
    double theta0, omega0;
    double x[2];
    bool u_prev;
    unsigned long long switches;
    LtiCache cache;
} ModelData;

#endif
