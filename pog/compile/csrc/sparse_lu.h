/* sparse_lu.h - sparse LU with diagonal pivots in a fixed fill-reducing order.

   The elimination plan (the pattern with its fill, the update targets in loop order) is
   built in Python (pog.compile.sparsity.sparse_lu_plan) and packed into one int array sp:
   sp[0] = number of values, sp[1..11] the offsets in sp of diag (n), lstart (n + 1), lrow,
   lpos, ustart (n + 1), ucol, upos, upd, the positions of the Jacobian and L nonzeros, and
   iperm (n). The values v (sp[0]) are the entries of the permuted matrix with its fill.

   Threshold pivoting on the matrix scaled by D = diag(|a_ii|)^(-1/2) (the stiff, badly
   scaled stores of a model: a compliance of 1e-8 next to a mass of 1e4; elimination
   without pivoting is invariant under that scaling): a pivot smaller than SP_TAU times
   the largest scaled entry below it fails the factorisation, and the caller uses the
   band LU with partial pivoting (band_lu.h) instead.

       int sp_factor(const int *sp, double *v, int n, double *s)
           v: in, the values; out, the factors (reciprocal pivots on the diagonal, as in
           band_factor). s: n doubles of scratch. Returns 0, or 1 when a pivot fails.
       void sp_solve(const int *sp, const double *v, double *x, int n)
           x (n): in, the right-hand side (permuted); out, the solution (permuted).

   Internal (static) functions, pasted into each model source; its kernels include this. */
#ifndef POG_SPARSE_LU_H
#define POG_SPARSE_LU_H
#include <math.h>

#define SP_TAU 0.01  /* the default threshold of HSL MA48 */
static int sp_factor(const int *sp, double *v, int n, double *s) {
    const int *diag = sp + sp[1], *ls = sp + sp[2], *lrow = sp + sp[3], *lpos = sp + sp[4];
    const int *us = sp + sp[5], *upos = sp + sp[7], *upd = sp + sp[8];
    int c = 0;
    for (int k = 0; k < n; k++) {
        s[k] = sqrt(fabs(v[diag[k]]));
        if (!(s[k] > 0.0) || !isfinite(s[k])) return 1;
    }
    for (int k = 0; k < n; k++) {
        /* |a_kk| / s_k >= SP_TAU |a_ik| / s_i */
        double piv = v[diag[k]], cmax = 0.0;
        for (int a = ls[k]; a < ls[k + 1]; a++) {
            double q = fabs(v[lpos[a]]) / s[lrow[a]];
            if (q > cmax) cmax = q;
        }
        if (!(fabs(piv) >= SP_TAU * cmax * s[k]) || piv == 0.0 || !isfinite(piv)) return 1;
        double d = 1.0 / piv;
        v[diag[k]] = d;  /* reciprocal pivots, as in band_factor */
        for (int a = ls[k]; a < ls[k + 1]; a++) {
            double l = (v[lpos[a]] *= d);
            if (l == 0.0) { c += us[k + 1] - us[k]; continue; }
            for (int b = us[k]; b < us[k + 1]; b++) v[upd[c++]] -= l * v[upos[b]];
        }
    }
    return 0;
}

static void sp_solve(const int *sp, const double *v, double *x, int n) {
    const int *diag = sp + sp[1], *ls = sp + sp[2], *lrow = sp + sp[3], *lpos = sp + sp[4];
    const int *us = sp + sp[5], *ucol = sp + sp[6], *upos = sp + sp[7];
    for (int k = 0; k < n; k++) {
        double xk = x[k];
        if (xk != 0.0) for (int a = ls[k]; a < ls[k + 1]; a++) x[lrow[a]] -= v[lpos[a]] * xk;
    }
    for (int k = n - 1; k >= 0; k--) {
        double acc = x[k];
        for (int b = us[k]; b < us[k + 1]; b++) acc -= v[upos[b]] * x[ucol[b]];
        x[k] = acc * v[diag[k]];
    }
}
#endif
