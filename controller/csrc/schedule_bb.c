/* The branch and bound of controller/_schedule_bb.py in C: the measurement times of eq. (18)
 * minimising trace(W P_N) (eqs. 16, 21), with the same bound, the same order of children
 * and the same resumable state, so that it answers as the numba kernel does. Built at
 * install time as the extension module onoff_cosim.controller._cschedule and called through
 * ctypes; numba compiles its kernel in seconds on a fresh install, this costs nothing.
 *
 * Matrices are row-major doubles; n states, p outputs, both at most SCHED_MAX. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

#define SCHED_MAX 16

typedef struct {
    int64_t a, N, n, p;
    const uint8_t *allowed;
    const double *Pall, *Pnone, *Apow, *Spow, *C, *R, *W;
} Tables;

/* out = X (r x k) Y (k x c) */
static void mm(const double *X, const double *Y, double *out, int r, int k, int c) {
    for (int i = 0; i < r * c; i++) out[i] = 0.0;
    for (int i = 0; i < r; i++)
        for (int j = 0; j < k; j++) {
            double x = X[i * k + j];
            for (int m = 0; m < c; m++) out[i * c + m] += x * Y[j * c + m];
        }
}

/* The inverse of the p x p matrix S (Gauss-Jordan, partial pivoting), S destroyed. */
static void inv(double *S, double *out, int p) {
    for (int i = 0; i < p * p; i++) out[i] = (i % (p + 1) == 0) ? 1.0 : 0.0;
    for (int col = 0; col < p; col++) {
        int piv = col;
        for (int r = col + 1; r < p; r++)
            if (fabs(S[r * p + col]) > fabs(S[piv * p + col])) piv = r;
        for (int c = 0; c < p; c++) {
            double t = S[col * p + c];
            S[col * p + c] = S[piv * p + c], S[piv * p + c] = t;
            t = out[col * p + c];
            out[col * p + c] = out[piv * p + c], out[piv * p + c] = t;
        }
        double d = S[col * p + col];
        for (int c = 0; c < p; c++) S[col * p + c] /= d, out[col * p + c] /= d;
        for (int r = 0; r < p; r++) {
            if (r == col) continue;
            double f = S[r * p + col];
            for (int c = 0; c < p; c++) S[r * p + c] -= f * S[col * p + c], out[r * p + c] -= f * out[col * p + c];
        }
    }
}

/* P <- P - P C'(C P C' + R)^-1 C P, symmetrised (eq. 20). */
static void measure(double *P, const Tables *t) {
    int n = (int)t->n, p = (int)t->p;
    double Ct[SCHED_MAX * SCHED_MAX], PCt[SCHED_MAX * SCHED_MAX], S[SCHED_MAX * SCHED_MAX], Si[SCHED_MAX * SCHED_MAX];
    double K[SCHED_MAX * SCHED_MAX], CP[SCHED_MAX * SCHED_MAX], KCP[SCHED_MAX * SCHED_MAX];
    for (int i = 0; i < p; i++)
        for (int j = 0; j < n; j++) Ct[j * p + i] = t->C[i * n + j];
    mm(P, Ct, PCt, n, n, p);
    mm(t->C, PCt, S, p, n, p);
    for (int i = 0; i < p * p; i++) S[i] += t->R[i];
    inv(S, Si, p);
    mm(PCt, Si, K, n, p, p);
    mm(t->C, P, CP, p, n, n);
    mm(K, CP, KCP, n, p, n);
    for (int i = 0; i < n * n; i++) KCP[i] = P[i] - KCP[i];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) P[i * n + j] = 0.5 * (KCP[i * n + j] + KCP[j * n + i]);
}

/* trace(W P_N) from the prior P0 at times[start], measuring at times[start:stop]. */
static double through(const double *P0, const int64_t *times, int64_t start, int64_t stop, const Tables *t) {
    int n = (int)t->n;
    double P[SCHED_MAX * SCHED_MAX], AP[SCHED_MAX * SCHED_MAX], At[SCHED_MAX * SCHED_MAX], next[SCHED_MAX * SCHED_MAX];
    for (int i = 0; i < n * n; i++) P[i] = P0[i];
    for (int64_t j = start; j < stop; j++) {
        measure(P, t);
        int64_t nxt = j + 1 < stop ? times[j + 1] : t->N, d = nxt - times[j];
        const double *A = t->Apow + d * n * n, *S = t->Spow + d * n * n;
        for (int r = 0; r < n; r++)
            for (int c = 0; c < n; c++) At[c * n + r] = A[r * n + c];
        mm(A, P, AP, n, n, n);
        mm(AP, At, next, n, n, n);
        for (int i = 0; i < n * n; i++) P[i] = next[i] + S[i];
    }
    double trace = 0.0;
    for (int r = 0; r < n; r++)
        for (int c = 0; c < n; c++) trace += t->W[r * n + c] * P[c * n + r];
    return trace;
}

/* The candidates of `level` with their bounds, sorted (stable); returns how many. */
static int64_t children(int64_t level, const int64_t *chosen, const Tables *t, int64_t *cand, double *cbound,
                        int64_t *times) {
    int64_t a = t->a, N = t->N, upper = level > 0 ? chosen[level - 1] : N, need = a - level - 1;
    int64_t count = 0, placed = 0, nn = t->n * t->n;
    int64_t *cl = cand + level * N;
    double *bl = cbound + level * N;
    for (int64_t j = 0; j < level; j++) times[a - 1 - j] = chosen[j];
    for (int64_t s = 0; s < upper; s++) {
        if (!t->allowed[s]) continue;
        if (placed >= need) {
            times[a - 1 - level] = s;
            const double *P = need == 0 ? t->Pnone + s * nn : t->Pall + s * nn;
            cl[count] = s;
            bl[count] = through(P, times, a - 1 - level, a, t);
            count++;
        }
        placed++;
    }
    for (int64_t j = 1; j < count; j++) {
        double b = bl[j];
        int64_t c = cl[j], m = j - 1;
        while (m >= 0 && bl[m] > b) bl[m + 1] = bl[m], cl[m + 1] = cl[m], m--;
        bl[m + 1] = b, cl[m + 1] = c;
    }
    return count;
}

/* The resumable search of _schedule_bb._search: f = [best, gap_lb], i = [level, nodes,
 * started]; out_rows > 0 collects every complete set below f[0] instead. Returns 1 once
 * the tree is exhausted, 0 when the budget ran out, -1 for sizes beyond SCHED_MAX. */
int onoff_schedule_search(int64_t a, const uint8_t *allowed, const double *Pall, const double *Pnone, int64_t N,
                          int64_t n, int64_t p, const double *Apow, const double *Spow, const double *C,
                          const double *R, const double *W, double gap, int64_t budget, int64_t *cand,
                          double *cbound, int64_t *ncand, int64_t *ptr, int64_t *chosen, int64_t *best_times,
                          double *f, int64_t *i, int64_t *out_sets, int64_t out_rows, double *out_cost,
                          int64_t *out_n, int64_t *times) {
    Tables t = {a, N, n, p, allowed, Pall, Pnone, Apow, Spow, C, R, W};
    int collect = out_rows > 0, done = 0;
    double best = f[0], gap_lb = f[1];
    int64_t level = i[0], nodes = i[1];
    if (n < 1 || n > SCHED_MAX || p < 1 || p > SCHED_MAX) return -1;
    if (i[2] == 0) {
        ncand[0] = children(0, chosen, &t, cand, cbound, times);
        ptr[0] = 0;
        i[2] = 1;
    }
    for (int64_t step = 0; step < budget; step++) {
        double *bl = cbound + level * N;
        if (ptr[level] >= ncand[level] || bl[ptr[level]] >= best - gap) {
            if (ptr[level] < ncand[level] && bl[ptr[level]] < best && bl[ptr[level]] < gap_lb) gap_lb = bl[ptr[level]];
            if (level == 0) {
                done = 1;
                break;
            }
            level--;
            continue;
        }
        int64_t k = ptr[level]++;
        chosen[level] = cand[level * N + k];
        nodes++;
        if (level == a - 1) {
            if (collect) {
                if (out_n[0] < out_rows) {
                    for (int64_t j = 0; j < a; j++) out_sets[out_n[0] * a + j] = chosen[j];
                    out_cost[out_n[0]] = bl[k];
                }
                out_n[0]++;
            } else if (bl[k] < best) {
                best = bl[k];
                for (int64_t j = 0; j < a; j++) best_times[j] = chosen[j];
            }
            continue;
        }
        level++;
        ncand[level] = children(level, chosen, &t, cand, cbound, times);
        ptr[level] = 0;
    }
    f[0] = best, f[1] = gap_lb;
    i[0] = level, i[1] = nodes;
    return done;
}

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_cschedule",
                                    "The schedule branch and bound in C (called through ctypes).", -1, NULL};

PyMODINIT_FUNC PyInit__cschedule(void) { return PyModule_Create(&module); }
