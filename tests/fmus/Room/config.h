/* Room: a room heated from an outside temperature, for the tests of operating points (issue 18).
 * Two states, the air and the wall temperatures (degrees C); the heater's power (kW) and a
 * draft (a heat gain on the air, kW) drive the air; the outside temperature, an input held at
 * its start value unless [plant.inputs] says otherwise, drives the wall. At rest (heater off)
 * the room sits at the outside temperature: x+ = A x + B u + d with d = Gamma_out T_out, an
 * affine plant whose operating point is far from 0. */
#ifndef ROOM_CONFIG_H
#define ROOM_CONFIG_H

#include <stdbool.h>
#include "lti.h"

#define MODEL_IDENTIFIER Room
#define INSTANTIATION_TOKEN "{2f6b1c9e-8d4a-4b3e-a5c7-9e1d2c3b4a5f}"

#define GET_REAL
#define SET_REAL
#define MODEL_EXCHANGE
#define NUMBER_OF_STATES 2
/* Its state nominals are 0 (fmi2GetNominalsOfContinuousStates), as a Dymola export's were:
 * CVode's absolute tolerance is the relative one times them. */
#define STATE_NOMINAL 0.0

typedef enum {
    vr_time = 0,
    vr_heater = 1,
    vr_draft = 2,
    vr_T_out = 3,
    vr_T_air = 4,
    vr_T_wall = 5,
    vr_T_air0 = 6,
    vr_T_wall0 = 7,
    vr_heater_at_start = 8, /* the heater input as initialisation saw it */
    vr_der_T_air = 9,
    vr_der_T_wall = 10
} ValueReference;

typedef struct {
    double heater, draft, T_out, T_air0, T_wall0, heater_at_start;
    double x[2];
    LtiCache cache;
} ModelData;

#endif
