/* sparse_lu.h - sparse LU with diagonal pivots in a fixed fill-reducing order.

   The elimination plan (the pattern with its fill, the update targets in loop order) is
   built in Python (pog.compile.sparsity.sparse_lu_plan) and packed into one int array sp:
   sp[0] = number of values, sp[1..11] the offsets in sp of diag (n), lstart (n + 1), lrow,
   lpos, ustart (n + 1), ucol, upos, upd, the positions of the Jacobian and L nonzeros, and
   iperm (n). The values v (sp[0]) are the entries of the permuted matrix with its fill.

   Diagonal pivots are accepted by the growth of the updates they cause, on the matrix
   scaled by D = diag(|a_ii|)^(-1/2) (B = D A D; the stiff, badly scaled stores of a model:
   a compliance of 1e-8 next to a mass of 1e4; elimination without pivoting is invariant
   under that scaling, and B has a unit diagonal). Step k updates b_ij -= l_ik u_kj (l, u
   scaled); the factorisation fails, and the caller uses the band LU with partial
   pivoting (band_lu.h) instead, when an update outgrows its row:
       |l_ik| max_j |u_kj| > SP_GROW ρ_i,    ρ_i = max(1, max_j |b_ij|)  (B before the LU)
   or a pivot has lost all but SP_TINY of its scaled size (|u_kk| < SP_TINY: the
   cancellation of a nearly singular matrix), is zero or not finite. Each row's entries
   then stay within n SP_GROW ρ_i, which bounds the backward error of every equation
   (Wilkinson: ~ n eps (|L||U|)_ij) relative to its own size. A large multiplier alone is
   no reason to pivot: a controller's filter reads a state through a large gain (a scaled
   entry of 100 next to its unit diagonal) that does not feed back; the classical
   threshold test |b_kk| >= τ max_i |b_ik| refused those and sent most of a wheel
   loader's factorisations to the dense band LU.

       int sp_size(const int *sp, int n)
           the doubles of v: the sp[0] values, then the factors packed in the order the
           solve reads them (the multipliers of L by column, U by row, the reciprocal
           pivots), so that a solve walks them in sequence instead of through lpos/upos.
       int sp_factor(const int *sp, double *v, int n, double *s)
           v (sp_size): in, the values; out, the factors (reciprocal pivots on the
           diagonal, as in band_factor), and packed after them. s: 2n doubles of scratch.
           Returns 0, or 1 when a pivot fails.
       void sp_solve(const int *sp, const double *v, double *x, int n)
           x (n): in, the right-hand side (permuted); out, the solution (permuted).

   Internal (static) functions, pasted into each model source; its kernels include this. */
#ifndef POG_SPARSE_LU_H
#define POG_SPARSE_LU_H
#include <math.h>

static int sp_size(const int *sp, int n) {
    return sp[0] + sp[sp[2] + n] + sp[sp[5] + n] + n;
}

#define SP_GROW 100.0  /* largest scaled update: 1/τ of the threshold τ = 0.01 of HSL MA48 */
#define SP_TINY 1e-10  /* smallest scaled pivot */
static int sp_factor(const int *sp, double *v, int n, double *s) {
    const int *diag = sp + sp[1], *ls = sp + sp[2], *lrow = sp + sp[3], *lpos = sp + sp[4];
    const int *us = sp + sp[5], *ucol = sp + sp[6], *upos = sp + sp[7], *upd = sp + sp[8];
    double *rho = s + n;  /* s: the scales 1/sqrt|a_kk|; rho: each row's largest |b_ij| */
    int c = 0;
    for (int k = 0; k < n; k++) {
        s[k] = 1.0 / sqrt(fabs(v[diag[k]]));
        if (!(s[k] > 0.0) || !isfinite(s[k])) return 1;
        rho[k] = 1.0;
    }
    for (int k = 0; k < n; k++) {
        for (int a = ls[k]; a < ls[k + 1]; a++) {
            double q = fabs(v[lpos[a]]) * s[lrow[a]] * s[k];
            if (q > rho[lrow[a]]) rho[lrow[a]] = q;
        }
        for (int b = us[k]; b < us[k + 1]; b++) {
            double q = fabs(v[upos[b]]) * s[k] * s[ucol[b]];
            if (q > rho[k]) rho[k] = q;
        }
    }
    for (int k = 0; k < n; k++) {
        double piv = v[diag[k]];
        if (!(fabs(piv) * s[k] * s[k] >= SP_TINY) || !isfinite(piv)) return 1;
        double d = 1.0 / piv, umax = 0.0;  /* max_j |u_kj| s_j */
        for (int b = us[k]; b < us[k + 1]; b++) {
            double q = fabs(v[upos[b]]) * s[ucol[b]];
            if (q > umax) umax = q;
        }
        v[diag[k]] = d;  /* reciprocal pivots, as in band_factor */
        for (int a = ls[k]; a < ls[k + 1]; a++) {
            const int i = lrow[a];
            double l = (v[lpos[a]] *= d);
            /* the scaled update l_ik u_kj s_i s_j, at its largest */
            if (!(fabs(l) * umax * s[i] <= SP_GROW * rho[i])) return 1;
            if (l == 0.0) { c += us[k + 1] - us[k]; continue; }
            for (int b = us[k]; b < us[k + 1]; b++) v[upd[c++]] -= l * v[upos[b]];
        }
    }
    double *f = v + sp[0];
    for (int a = 0; a < ls[n]; a++) *f++ = v[lpos[a]];
    for (int b = 0; b < us[n]; b++) *f++ = v[upos[b]];
    for (int k = 0; k < n; k++) *f++ = v[diag[k]];
    return 0;
}

static void sp_solve(const int *sp, const double *v, double *x, int n) {
    const int *ls = sp + sp[2], *lrow = sp + sp[3], *us = sp + sp[5], *ucol = sp + sp[6];
    const double *lv = v + sp[0], *uv = lv + ls[n], *dv = uv + us[n];
    for (int k = 0; k < n; k++) {
        const double xk = x[k];
        if (xk != 0.0) for (int a = ls[k]; a < ls[k + 1]; a++) x[lrow[a]] -= lv[a] * xk;
    }
    for (int k = n - 1; k >= 0; k--) {
        double acc = x[k];
        for (int b = us[k]; b < us[k + 1]; b++) acc -= uv[b] * x[ucol[b]];
        x[k] = acc * dv[k];
    }
}
#endif
