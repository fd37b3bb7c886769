/* A fuzz of the exported controller's API (issue 32), built with the export's sources under
 * -fsanitize=address,undefined -fno-sanitize-recover by tests/orchestrator/test_controller_mcu.py.
 *
 * Call patterns drawn by a fixed xorshift: steps in order, repeated, out of order, negative,
 * at and past the horizon; resyncs forward and backward; y normal, NaN, +-inf, 1e308, -1e6,
 * a denormal; NULL controller, bit and y. Every call's status is checked against the one the
 * API defines, the bit against OFF on an error, the controller struct against its copy
 * before a failed call (memcmp), and a non-finite or far-off y at a measurement against
 * `rejected` (never `corrected`). Prints the counts of what it exercised; exits 1 naming the
 * first failed check. PLAN and PLAN_H name the export's plan. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "onoff_controller.h"
#include PLAN_H

static unsigned long long state = 88172645463325252ull;
static unsigned long long draw(void) {
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return state;
}
static int pick(int n) { return (int)(draw() % (unsigned long long)n); }

#define CHECK(cond, what)                                                                          \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            printf("FAILED call %ld: %s (k=%d, ctl.k=%d)\n", calls, what, k, ctl.k);               \
            exit(1);                                                                               \
        }                                                                                          \
    } while (0)

static long calls, counts[8], rejected_bad, budget_hits, resyncs;

int main(int argc, char **argv) {
    static onoff_controller ctl, before;
    const onoff_plan *p = &PLAN;
    long runs = argc > 1 ? atol(argv[1]) : 2000, run;
    int k = 0;
    CHECK(onoff_init(NULL, p) == ONOFF_ERR_NULL, "init of a NULL controller");
    CHECK(onoff_init(&ctl, NULL) == ONOFF_ERR_NULL, "init with a NULL plan");
    {
        unsigned char bit = 7;
        CHECK(onoff_step(&ctl, 0, 0, NULL, &bit) == ONOFF_ERR_PLAN && bit == 0, "a step after a failed init");
        CHECK(onoff_resync(&ctl, 1) == ONOFF_ERR_PLAN, "a resync after a failed init");
    }
    for (run = 0; run < runs; run++) {
        CHECK(onoff_init(&ctl, p) == ONOFF_OK, "init");
        while (ctl.k < p->horizon || pick(4) != 0) {
            onoff_real y[ONOFF_OUTPUTS];
            unsigned char bitv = 9, *bit = &bitv;
            const onoff_real *yp = y;
            onoff_controller *c = &ctl;
            int have = pick(8) != 0, kind = pick(12), expect, status, o, i, j, bad = 0;
            int missed = ctl.missed, rejected = ctl.rejected;
            calls++;
            switch (pick(10)) { /* which step */
            case 0: k = ctl.k - 1 - pick(3); break;
            case 1: k = ctl.k + 1 + pick(3); break;
            case 2: k = p->horizon + pick(3); break;
            case 3: k = -1 - pick(5); break;
            default: k = ctl.k;
            }
            for (o = 0; o < p->outputs; o++) { /* near C xhat: accepted but for the gate's tails */
                onoff_real Cx = ONOFF_R(0.0);
                for (i = 0; i < p->states; i++) Cx += p->C[o * p->states + i] * ctl.x[i];
                y[o] = Cx + (onoff_real)((double)pick(2001) - 1000.0) * ONOFF_R(1e-5);
            }
            switch (kind) {
            case 0: y[0] = (onoff_real)NAN; bad = 1; break;
            case 1: y[0] = (onoff_real)INFINITY; bad = 1; break;
            case 2: y[0] = -(onoff_real)INFINITY; bad = 1; break;
            case 3: y[0] = ONOFF_REAL_MAX; bad = 1; break; /* 1e308 in double; float's largest in single */
            case 4: y[0] = ONOFF_R(-1e6); bad = 1; break;
#ifdef ONOFF_PRECISION_DOUBLE
            case 5: y[0] = ONOFF_R(1e308); bad = 1; break;
#endif
#ifdef ONOFF_PRECISION_DOUBLE
            case 6: y[0] = DBL_MIN / 16.0; break; /* a denormal */
#else
            case 6: y[0] = FLT_MIN / 16.0f; break;
#endif
            default: break;
            }
            switch (pick(40)) { /* NULLs */
            case 0: c = NULL; break;
            case 1: bit = NULL; break;
            case 2: yp = NULL; break;
            default: break;
            }
            if (pick(15) == 0) { /* a resync instead of a step */
                int to = pick(3) == 0 ? ctl.k - 1 : ctl.k + pick(4);
                if (pick(20) == 0) to = p->horizon + 1;
                memcpy(&before, &ctl, sizeof ctl);
                status = onoff_resync(c, to);
                expect = !c ? ONOFF_ERR_NULL : to > p->horizon ? ONOFF_ERR_HORIZON : to < before.k ? ONOFF_ERR_STEP : ONOFF_OK;
                CHECK(status == expect, "resync status");
                if (status != ONOFF_OK) {
                    CHECK(memcmp(&before, &ctl, sizeof ctl) == 0, "a failed resync changed the controller");
                } else {
                    CHECK(ctl.k == to, "resync did not reach its step");
                    for (j = before.k; j < to; j++) missed += p->measurement_index[j] >= 0;
                    CHECK(ctl.missed == missed, "resync: its measurements count as missed");
                    resyncs++;
                }
                continue;
            }
            memcpy(&before, &ctl, sizeof ctl);
            status = onoff_step(c, k, have, yp, bit);
            if (!c || !bit || (have && !yp))
                expect = ONOFF_ERR_NULL;
            else if (k >= p->horizon)
                expect = ONOFF_ERR_HORIZON;
            else if (k != before.k)
                expect = ONOFF_ERR_STEP;
            else
                expect = ONOFF_OK;
            counts[-expect]++;
            CHECK(status == expect, "step status");
            if (bit) CHECK(*bit == 0 || (status == ONOFF_OK && *bit == 1), "the bit: OFF on an error, else 0/1");
            if (status != ONOFF_OK) {
                CHECK(memcmp(&before, &ctl, sizeof ctl) == 0, "a failed step changed the controller");
                continue;
            }
            CHECK(ctl.k == k + 1, "the next step");
            j = p->measurement_index[k];
            if (j >= 0 && !have) CHECK(ctl.missed == missed + 1 && !ctl.corrected, "a missed measurement is counted");
            if (j >= 0 && have && bad) {
                CHECK(ctl.rejected == rejected + 1 && !ctl.corrected, "a bad y is rejected, not corrected with");
                rejected_bad++;
            }
            if (j < 0) CHECK(ctl.rejected == rejected && ctl.missed == missed && !ctl.corrected, "no measurement here");
            for (i = 0; i < p->states; i++) CHECK(isfinite(ctl.x[i]) && isfinite(ctl.xpost[i]), "a finite estimate");
            if (ctl.updated) {
                CHECK(isfinite(ctl.tail_cost) && ctl.tail_cost >= ONOFF_R(0.0), "a finite tail cost");
                CHECK(ctl.tail_gap >= ONOFF_R(0.0) && (ctl.budget_hit || ctl.tail_gap == ONOFF_R(0.0)), "the gap");
                CHECK(ONOFF_NODE_BUDGET == 0 || ctl.nodes <= ONOFF_NODE_BUDGET, "the node budget holds");
                budget_hits += ctl.budget_hit;
            }
        }
    }
    printf("calls %ld ok %ld step %ld plan %ld horizon %ld null %ld rejected %ld budget_hit %ld resync %ld\n", calls,
           counts[0], counts[1], counts[2], counts[3], counts[4], rejected_bad, budget_hits, resyncs);
    return 0;
}
