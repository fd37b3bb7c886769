/* The exported controller in a closed loop on a design model, for
 * tests/orchestrator/test_controller_mcu.py: reads from stdin (numbers as C99 reads them,
 * hexadecimal floats included) S runs of the plant x(k+1) = A x + B u + d + Bw w(k), y = C x + v
 * (A n x n, B n, d n, Bw n x m, C p x n; then per run x(0) n and per step w(k) m, v(k) p), steps the
 * controller once a period with y at the plan's measurement times, and prints each run's
 * final state (%a, the plant in double whatever the controller's precision). PLAN and
 * PLAN_H name the export's plan. */
#include <stdio.h>
#include <stdlib.h>

#include "onoff_controller.h"
#include PLAN_H

#define MAXN 8

static double number(void) {
    double v;
    if (scanf("%lf", &v) != 1) exit(3);
    return v;
}

int main(void) {
    static onoff_controller ctl;
    const onoff_plan *p = &PLAN;
    int S, n, m, q, N, s, i, j, k;
    double A[MAXN * MAXN], B[MAXN], d[MAXN], Bw[MAXN * MAXN], C[MAXN * MAXN];
    if (scanf("%d %d %d %d %d", &S, &n, &m, &q, &N) != 5 || n > MAXN || m > MAXN || q > MAXN) return 3;
    for (i = 0; i < n * n; i++) A[i] = number();
    for (i = 0; i < n; i++) B[i] = number();
    for (i = 0; i < n; i++) d[i] = number();
    for (i = 0; i < n * m; i++) Bw[i] = number();
    for (i = 0; i < q * n; i++) C[i] = number();
    for (s = 0; s < S; s++) {
        double x[MAXN], next[MAXN], w[MAXN];
        if (onoff_init(&ctl, p) != ONOFF_OK) return 2;
        for (i = 0; i < n; i++) x[i] = number();
        for (k = 0; k < N; k++) {
            onoff_real y[ONOFF_OUTPUTS];
            double v;
            unsigned char bit;
            for (j = 0; j < m; j++) w[j] = number();
            for (i = 0; i < q; i++) { /* y = C x + v in double, in numpy's order, then the controller's type */
                double Cx = 0.0;
                for (j = 0; j < n; j++) Cx += C[i * n + j] * x[j];
                v = number();
                y[i] = (onoff_real)(Cx + v);
            }
            if (onoff_step(&ctl, k, p->measurement_index[k] >= 0, y, &bit) != ONOFF_OK) return 2;
            for (i = 0; i < n; i++) { /* (A x + B u + d) + Bw w, numpy's order */
                double Ax = 0.0, Bww = 0.0;
                for (j = 0; j < n; j++) Ax += A[i * n + j] * x[j];
                for (j = 0; j < m; j++) Bww += Bw[i * m + j] * w[j];
                next[i] = Ax + B[i] * (double)p->levels[bit] + d[i] + Bww;
            }
            for (i = 0; i < n; i++) x[i] = next[i];
        }
        for (i = 0; i < n; i++) printf("%a%c", x[i], i + 1 < n ? ' ' : '\n');
    }
    return 0;
}
