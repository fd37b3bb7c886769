/* Faulty: the paper's leg joint with a fault switched on by parameters, for the tests.
 * fault = 0 none, 1 NaN angle output, 2 doStep never returns, 3 abort(), 4 segfault,
 * 5 doStep returns an error, 6 prints a banner to stdout at every step, 7 the plant no
 * longer moves after an FMI reset (a fresh instance does), 8 refuses to set w, 9 a finite but absurd
 * angle output (1e200), 10 doStep returns the status -1, which FMI does not define, 14 steps end at
 * the default experiment's stopTime (2.5e-3 s) unless the importer defines one (20-sim's exports); each from time >= fault_time, and only in runs that start
 * with theta0 > fault_above (so that a campaign can fail in some samples only). */
#ifndef FAULTY_CONFIG_H
#define FAULTY_CONFIG_H

#include <stdbool.h>
#include "lti.h"

#define MODEL_IDENTIFIER Faulty
#define INSTANTIATION_TOKEN "{7c0e5f3a-1b2d-4e6f-9a8b-3c4d5e6f7a8b}"

#define GET_REAL
#define SET_REAL
#define GET_INTEGER
#define SET_INTEGER
#define SET_BOOLEAN
#define GET_BOOLEAN

typedef enum {
    vr_time = 0,
    vr_u = 1,
    vr_w = 2,
    vr_theta = 3,
    vr_omega = 4,
    vr_theta0 = 5,
    vr_omega0 = 6,
    vr_fault = 7,
    vr_fault_time = 8,
    vr_fault_above = 9,
    vr_phi = 10, /* the state itself, as a local with a start value (as tool exports have) */
    vr_dphi = 11,
    vr_theta_neg = 12 /* an output that is the negated state (as some exports' sign conventions have) */
} ValueReference;

typedef struct {
    bool u;
    double w, theta0, omega0, fault_time, fault_above;
    int fault;
    bool phi_set, dphi_set; /* a start value was set for the state locals */
    int starts; /* setStartValues calls since instantiation (calloc'd to 0, kept by reset) */
    bool forked; /* fault 11 has forked its helper (once an instance) */
    double x[2];
    LtiCache cache;
} ModelData;

#endif
