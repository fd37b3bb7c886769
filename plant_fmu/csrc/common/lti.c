/* Exact zero-order-hold stepping of an LTI ODE; see lti.h. */
#include <math.h>
#include <string.h>
#include "lti.h"

#define M_MAX (LTI_MAX_STATES + LTI_MAX_INPUTS)

static void matmul(int n, double a[M_MAX][M_MAX], double b[M_MAX][M_MAX],
                   double out[M_MAX][M_MAX]) {
    double t[M_MAX][M_MAX];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++) s += a[i][k] * b[k][j];
            t[i][j] = s;
        }
    memcpy(out, t, sizeof(t));
}

/* expm by scaling and squaring: scale so the 1-norm is at most 1/4, sum the
 * Taylor series to 20 terms (truncation below 1e-30 relative), square back. */
static bool expm(int n, double m[M_MAX][M_MAX], double out[M_MAX][M_MAX]) {
    double norm = 0.0;
    for (int j = 0; j < n; j++) {
        double col = 0.0;
        for (int i = 0; i < n; i++) col += fabs(m[i][j]);
        if (col > norm) norm = col;
    }
    if (!isfinite(norm)) return false;
    int s = 0;
    if (norm > 0.25) s = (int)ceil(log2(norm / 0.25));
    double scale = ldexp(1.0, -s);
    double a[M_MAX][M_MAX], term[M_MAX][M_MAX], sum[M_MAX][M_MAX];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            a[i][j] = m[i][j] * scale;
            term[i][j] = (i == j) ? 1.0 : 0.0;
            sum[i][j] = term[i][j];
        }
    for (int k = 1; k <= 20; k++) {
        matmul(n, term, a, term);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                term[i][j] /= k;
                sum[i][j] += term[i][j];
            }
    }
    for (int k = 0; k < s; k++) matmul(n, sum, sum, sum);
    memcpy(out, sum, sizeof(sum));
    return true;
}

void ltiInvalidate(LtiCache *cache) { cache->h = 0.0; }

bool ltiStep(LtiCache *cache, int nx, int nu, const double *Ac, const double *Bc,
             double h, double *x, const double *v) {
    if (cache->h != h || cache->nx != nx || cache->nu != nu) {
        int n = nx + nu;
        double m[M_MAX][M_MAX] = {{0.0}}, e[M_MAX][M_MAX];
        for (int i = 0; i < nx; i++) {
            for (int j = 0; j < nx; j++) m[i][j] = Ac[i * nx + j] * h;
            for (int j = 0; j < nu; j++) m[i][nx + j] = Bc[i * nu + j] * h;
        }
        if (!expm(n, m, e)) return false;
        for (int i = 0; i < nx; i++) {
            for (int j = 0; j < nx; j++) cache->Phi[i][j] = e[i][j];
            for (int j = 0; j < nu; j++) cache->Gamma[i][j] = e[i][nx + j];
        }
        cache->nx = nx;
        cache->nu = nu;
        cache->h = h;
    }
    double next[LTI_MAX_STATES];
    for (int i = 0; i < nx; i++) {
        double s = 0.0;
        for (int j = 0; j < nx; j++) s += cache->Phi[i][j] * x[j];
        for (int j = 0; j < nu; j++) s += cache->Gamma[i][j] * v[j];
        next[i] = s;
    }
    for (int i = 0; i < nx; i++) x[i] = next[i];
    return true;
}
