/* Exact stepping of a linear time-invariant ODE with inputs held over the step.
 *
 *   dx/dt = Ac x + Bc v,  v constant on [t, t + h)
 *   x(t + h) = Phi(h) x(t) + Gamma(h) v,
 *   [Phi Gamma; 0 I] = expm([Ac Bc; 0 0] h)          (Van Loan's block form)
 *
 * The matrix exponential uses scaling and squaring of a Taylor polynomial.
 * LtiCache holds Phi and Gamma for the last step size and is recomputed when
 * the step size or the dynamics change.
 */
#ifndef ONOFF_LTI_H
#define ONOFF_LTI_H

#include <stdbool.h>

#define LTI_MAX_STATES 4
#define LTI_MAX_INPUTS 2

typedef struct {
    int nx, nu;
    double h;         /* step size the cache holds, 0 when invalid */
    double Phi[LTI_MAX_STATES][LTI_MAX_STATES];
    double Gamma[LTI_MAX_STATES][LTI_MAX_INPUTS];
} LtiCache;

/* Invalidate the cache (after a parameter change). */
void ltiInvalidate(LtiCache *cache);

/* x <- Phi(h) x + Gamma(h) v, with Ac (nx x nx) and Bc (nx x nu) row-major.
 * Returns false if the exponential could not be formed (non-finite data). */
bool ltiStep(LtiCache *cache, int nx, int nu, const double *Ac, const double *Bc,
             double h, double *x, const double *v);

#endif
