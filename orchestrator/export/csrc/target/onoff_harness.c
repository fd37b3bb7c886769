/* The one place that calls the exported controller for the target figures (issue 32): the
 * same file is cross-compiled into the Cortex-M4F image that onoff_cosim.orchestrator.export.target
 * emulates and compiled for this machine (a shared library) to run many seeds natively.
 *
 * The caller (the emulator, or ctypes) writes harness_have and harness_y, calls
 * harness_step(k) and reads harness_status, harness_bit and the step's results copied out of
 * the controller (whose layout differs between the host and the target). ONOFF_HARNESS_PLAN
 * names the export's plan (-DONOFF_HARNESS_PLAN=<name>_plan).
 *
 * It calls the step of the export's API, the status apart from the bit:
 * onoff_step(&ctl, k, have, y, &bit), y of onoff_real (float with --precision single). */
#include <stdint.h>

#include "onoff_controller.h"

#ifndef ONOFF_HARNESS_PLAN
#error "define ONOFF_HARNESS_PLAN as the export's plan (<name>_plan)"
#endif

#if !defined(ONOFF_OK) || !(defined(ONOFF_PRECISION_SINGLE) || defined(ONOFF_PRECISION_DOUBLE))
#error "the harness calls the export's API of onoff_step(&ctl, k, have, y, &bit) with onoff_real"
#endif
typedef onoff_real harness_real;

extern const onoff_plan ONOFF_HARNESS_PLAN;

onoff_controller harness_ctl;
harness_real harness_y[ONOFF_OUTPUTS];
int32_t harness_have;
int32_t harness_status;
uint8_t harness_bit;
int32_t harness_updated;
uint32_t harness_nodes;
int32_t harness_budget_hit;
harness_real harness_tail_gap;

/* What the target's ABI makes of the controller, read from the image (its RAM), and the width
 * of a measured value. */
const uint32_t harness_sizeof_controller = (uint32_t)sizeof(onoff_controller);
const uint32_t harness_sizeof_real = (uint32_t)sizeof(harness_real);

int32_t harness_init(void) {
    harness_status = onoff_init(&harness_ctl, &ONOFF_HARNESS_PLAN);
    return harness_status;
}

int32_t harness_step(int32_t k) {
    unsigned char bit = 0;
    harness_status = onoff_step(&harness_ctl, (int)k, (int)harness_have, harness_y, &bit);
    harness_budget_hit = harness_ctl.budget_hit;
    harness_tail_gap = harness_ctl.tail_gap;
    harness_bit = (uint8_t)bit;
    harness_updated = harness_ctl.updated;
    harness_nodes = (uint32_t)harness_ctl.nodes;
    return harness_status;
}
