/* trapezoidal.c - the fixed-step trapezoidal rule for L(t) x' = r(t, x, u, p, w).

   Method: from t0 with step h, each step solves
       L(t1) (x1 - x0) = h/2 (r(t0, x0) + r(t1, x1))
   by Newton's method with the exact Jacobian (simplified Newton: the matrix
   L(t1) - h/2 ∂r/∂x(t1, x0) is factorised once per step, or once per run when flags&1,
   i.e. constant L and constant Jacobian; a single Newton step is exact when flags&2,
   i.e. r affine in x). The matrix is stored as a band (band_lu.h) in the ordering iperm.

   int pog_trap(double t0, double h, int nsteps, const double *x0, const double *U, int m,
                const double *W, int nw, const double *p, double *X,
                const int *lr, const int *lc, const int *band, const int *iperm,
                const int *jpos, const int *lpos,
                int max_newton, double tol, int flags, int *info)
       t0, h, nsteps  the first time (s), the step (s) and the number of steps
       x0 (n)         the state at t0
       U, W           the inputs (m per point) and run-time values (nw per point) at the
                      nsteps + 1 grid points t0 + k h, row-major; m, nw their row lengths
                      (at least 1)
       p              the parameter vector
       X              out: the states at the grid points ((nsteps + 1) x n, row-major)
       lr, lc         rows and columns of the POG_NL nonzeros of L
       band           {kl, ku} of the Newton matrix in the ordering iperm (n: position of
                      each state); jpos (POG_NNZ), lpos (POG_NL): band storage indices of
                      the Jacobian and L nonzeros (CompiledModel.band_structure())
       max_newton     Newton iterations per step at most; tol their relative tolerance
                      (|dx| <= tol (1 + |x1|), max norms)
       flags          1 factorise once per run, 2 r affine in x, 4 stop at the first step
                      after which an event function of pog_events changed sign
       info (1)       out: the reason of a failure
   Returns the number of steps done (fewer than nsteps if flags&4 and an event function
   changed sign: the state after that step is the last one in X), or -(k+1) if step k failed
   (info[0]: 1 singular matrix, 2 non-finite state, 3 no convergence, 4 out of memory). */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "pog_model.h"
#include "band_lu.h"
#include "linear.h"

/* 1 when some event function changed sign from g0 to g1 (POG_NEV values each) */
static int events_changed(const double *g0, const double *g1) {
    for (int k = 0; k < POG_NEV; k++)
        if ((g0[k] < 0 && g1[k] >= 0) || (g0[k] > 0 && g1[k] <= 0)) return 1;
    return 0;
}

int pog_trap(double t0, double h, int nsteps, const double *x0, const double *U, int m,
             const double *W, int nw, const double *p, double *X,
             const int *lr, const int *lc, const int *band, const int *iperm,
             const int *jpos, const int *lpos,
             int max_newton, double tol, int flags, int *info) {
    const int n = POG_N, kl = band[0], ku = band[1], ld = 2 * kl + ku + 1;
    const int reuse = flags & 1, affine = flags & 2, with_events = (flags & 4) && POG_NEV > 0;
    double *mem = (double *)malloc(sizeof(double) * ((size_t)ld * n + 6 * (size_t)n + POG_NL + POG_NNZ + 2 * POG_NEV + 8));
    int *piv = (int *)malloc(sizeof(int) * (size_t)(n + 1));
    if (!mem || !piv) { free(mem); free(piv); info[0] = 4; return -1; }
    pog_lin S = {n, kl, ku, ld, iperm, mem, mem + (size_t)ld * n, piv};
    double *r0 = S.tmp + n, *r1 = r0 + n, *dx = r1 + n, *x1 = dx + n, *diff = x1 + n;
    double *lv = diff + n, *jv = lv + POG_NL, *g0 = jv + POG_NNZ, *g1 = g0 + POG_NEV;
    int ret = nsteps;
    memcpy(X, x0, sizeof(double) * n);
    pog_rhs(t0, x0, U, p, W, r0);
    if (with_events) pog_events(t0, x0, U, p, W, g0);
    info[0] = 0;
    int have = 0;
    for (int s = 0; s < nsteps; s++) {
        double tb = t0 + (s + 1) * h;
        const double *xa = X + (size_t)s * n;
        const double *ub = U + (size_t)(s + 1) * m, *wb = W + (size_t)(s + 1) * nw;
        if (!reuse || !have) {
            pog_L(tb, 0, 0, p, wb, lv);
            pog_jac(tb, xa, ub, p, wb, jv);
            memset(S.ab, 0, sizeof(double) * (size_t)ld * n);
            for (int k = 0; k < POG_NL; k++) S.ab[lpos[k]] += lv[k];
            for (int k = 0; k < POG_NNZ; k++) S.ab[jpos[k]] -= 0.5 * h * jv[k];
            if (band_factor(S.ab, S.piv, n, kl, ku)) { info[0] = 1; ret = -(s + 1); goto done; }
            have = 1;
        }
        memcpy(x1, xa, sizeof(double) * n);
        int converged = 0;
        for (int it = 0; it < max_newton; it++) {
            pog_rhs(tb, x1, ub, p, wb, r1);
            for (int i = 0; i < n; i++) { diff[i] = x1[i] - xa[i]; dx[i] = 0.5 * h * (r0[i] + r1[i]); }
            for (int k = 0; k < POG_NL; k++) dx[lr[k]] -= lv[k] * diff[lc[k]];
            lin_solve(&S, dx);
            double nrm = 0, scale = 0;
            for (int i = 0; i < n; i++) {
                x1[i] += dx[i];
                double a = fabs(dx[i]), b = fabs(x1[i]);
                if (a > nrm) nrm = a;
                if (b > scale) scale = b;
            }
            if (!isfinite(nrm) || !isfinite(scale)) { info[0] = 2; ret = -(s + 1); goto done; }
            if (affine || nrm <= tol * (1.0 + scale)) { converged = 1; break; }
        }
        if (!converged) { info[0] = 3; ret = -(s + 1); goto done; }
        double *xb = X + (size_t)(s + 1) * n;
        memcpy(xb, x1, sizeof(double) * n);
        pog_rhs(tb, x1, ub, p, wb, r0);
        if (with_events) {
            pog_events(tb, x1, ub, p, wb, g1);
            if (events_changed(g0, g1)) { ret = s + 1; goto done; }
            memcpy(g0, g1, sizeof(double) * POG_NEV);
        }
    }
done:
    free(mem); free(piv);
    return ret;
}
