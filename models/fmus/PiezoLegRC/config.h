/* PiezoLegRC: the leg joint with the piezo's electrical charging as a third state. */
#ifndef PIEZOLEGRC_CONFIG_H
#define PIEZOLEGRC_CONFIG_H

#include <stdbool.h>
#include "lti.h"

#define MODEL_IDENTIFIER PiezoLegRC
#define INSTANTIATION_TOKEN "{b3e0c7a2-48d1-4f6e-8c55-2a9e1d7f4c63}"

/* The accessors model.c implements; the shared glue supplies the rest (instance.c). */
#define GET_REAL
#define SET_REAL

typedef enum {
    vr_time = 0,
    vr_drive = 1,
    vr_supply_ripple = 2,
    vr_angle = 3,
    vr_rate = 4,
    vr_v_piezo = 5,
    vr_supply_energy = 6,
    vr_omega_n = 7,
    vr_zeta = 8,
    vr_gain = 9,
    vr_tau = 10,
    vr_C_piezo = 11,
    vr_angle_start = 12,
    vr_rate_start = 13,
    vr_angle_stop = 14,
    vr_v_piezo_start = 15
} ValueReference;

typedef struct {
    double drive, supply_ripple;                 /* inputs [V] */
    double omega_n, zeta, gain, tau, C_piezo;    /* physics */
    double angle_start, rate_start, v_piezo_start, angle_stop;  /* initial state, stop [rad] */
    double x[3];                                 /* angle, rate, v_piezo */
    double supply_energy;                        /* J drawn from the supply */
    double Ac[3][3], Bc[3];
    bool dirty;                                  /* Ac, Bc need rebuilding */
    LtiCache cache;
} ModelData;

#endif
