/* The one place that calls the exported controller for the target figures (issue 32): the
 * same file is cross-compiled into the Cortex-M4F image that onoff_cosim.orchestrator.export.target
 * emulates and compiled for this machine (a shared library) to run many seeds natively.
 *
 * The caller (the emulator, or ctypes) writes harness_have and harness_y, calls
 * harness_step(k) and reads harness_status, harness_bit and the step's results copied out of
 * the controller (whose layout differs between the host and the target). ONOFF_HARNESS_PLAN
 * names the export's plan (-DONOFF_HARNESS_PLAN=<name>_plan).
 *
 * It builds against both forms of the step: the status apart from the bit (ONOFF_OK defined,
 * onoff_step(&ctl, k, have, y, &bit)) and the bit as the return value (onoff_step(&ctl, k,
 * have, y), negative on error). */
#include <stdint.h>

#include "onoff_controller.h"

#ifndef ONOFF_HARNESS_PLAN
#error "define ONOFF_HARNESS_PLAN as the export's plan (<name>_plan)"
#endif

#if defined(ONOFF_PRECISION_SINGLE) || defined(ONOFF_PRECISION_DOUBLE)
typedef onoff_real harness_real;
#else
typedef double harness_real;
#endif

extern const onoff_plan ONOFF_HARNESS_PLAN;

onoff_controller harness_ctl;
harness_real harness_y[ONOFF_OUTPUTS];
int32_t harness_have;
int32_t harness_status;
uint8_t harness_bit;
int32_t harness_updated;
uint32_t harness_nodes;
int32_t harness_budget_hit;

/* What the target's ABI makes of the controller, read from the image (its RAM), and the width
 * of a measured value. */
const uint32_t harness_sizeof_controller = (uint32_t)sizeof(onoff_controller);
const uint32_t harness_sizeof_real = (uint32_t)sizeof(harness_real);

int32_t harness_init(void) {
    harness_status = onoff_init(&harness_ctl, &ONOFF_HARNESS_PLAN);
    return harness_status;
}

int32_t harness_step(int32_t k) {
#ifdef ONOFF_OK
    unsigned char bit = 0;
    harness_status = onoff_step(&harness_ctl, (int)k, (int)harness_have, harness_y, &bit);
    harness_budget_hit = harness_ctl.budget_hit;
#else
    int bit = onoff_step(&harness_ctl, (int)k, (int)harness_have, harness_y);
    harness_status = bit < 0 ? bit : 0;
    bit = bit < 0 ? 0 : bit;
    harness_budget_hit = 0;
#endif
    harness_bit = (uint8_t)bit;
    harness_updated = harness_ctl.updated;
    harness_nodes = (uint32_t)harness_ctl.nodes;
    return harness_status;
}
