/* band_lu.h - banded LU factorisation with partial pivoting, and the solve with it.

   Storage (LAPACK dgbtrf layout, column-major): entry (i, j) of an n x n matrix with kl
   subdiagonals and ku superdiagonals lives at ab[j*ld + kv + i - j], kv = kl + ku,
   ld = 2 kl + ku + 1; the extra kl diagonals above hold the fill of row exchanges. A
   dense matrix is the band kl = ku = n - 1. The kernels permute the matrix to a small
   bandwidth first (reverse Cuthill-McKee, pog.compile.sparsity), so that a chain of
   stages costs O(n) per factorisation.

       int band_factor(double *ab, int *piv, int n, int kl, int ku)
           ab (ld x n): in, the matrix; out, L (unit lower, below the diagonal) and U with
           the reciprocals of its pivots on the diagonal. piv (n): out, the row exchanged
           with row k at step k. Returns 0, or 1 when a pivot is zero or not finite.
       void band_solve(const double *ab, const int *piv, double *b, int n, int kl, int ku)
           b (n): in, the right-hand side; out, the solution with the factors of band_factor.

   Internal (static) functions, pasted into each model source; its kernels include this. */
#ifndef POG_BAND_LU_H
#define POG_BAND_LU_H
#include <math.h>
#include <stddef.h>

#define AB(i, j) ab[(size_t)(j) * ld + kv + (i) - (j)]

static int band_factor(double *ab, int *piv, int n, int kl, int ku) {
    const int kv = kl + ku, ld = 2 * kl + ku + 1;
    for (int k = 0; k < n; k++) {
        int km = kl < n - 1 - k ? kl : n - 1 - k;
        int pr = k; double best = fabs(AB(k, k));
        for (int i = k + 1; i <= k + km; i++) { double v = fabs(AB(i, k)); if (v > best) { best = v; pr = i; } }
        piv[k] = pr;
        if (best == 0.0 || !isfinite(best)) return 1;
        int jl = k + kv < n - 1 ? k + kv : n - 1;
        if (pr != k) for (int j = k; j <= jl; j++) { double tmp = AB(k, j); AB(k, j) = AB(pr, j); AB(pr, j) = tmp; }
        double d = 1.0 / AB(k, k);
        AB(k, k) = d;  /* the solves multiply by the reciprocal pivots: no division chain */
        for (int i = k + 1; i <= k + km; i++) AB(i, k) *= d;
        for (int j = k + 1; j <= jl; j++) {
            double akj = AB(k, j);
            if (akj == 0.0) continue;
            double *col = &AB(0, j);  /* AB(i, j) = col[i] */
            const double *lk = &AB(0, k);
            for (int i = k + 1; i <= k + km; i++) col[i] -= lk[i] * akj;
        }
    }
    return 0;
}

static void band_solve(const double *ab, const int *piv, double *b, int n, int kl, int ku) {
    const int kv = kl + ku, ld = 2 * kl + ku + 1;
    for (int k = 0; k < n; k++) {
        int pr = piv[k];
        if (pr != k) { double tmp = b[k]; b[k] = b[pr]; b[pr] = tmp; }
        int km = kl < n - 1 - k ? kl : n - 1 - k;
        double bk = b[k];
        if (bk != 0.0) for (int i = k + 1; i <= k + km; i++) b[i] -= AB(i, k) * bk;
    }
    for (int j = n - 1; j >= 0; j--) {
        b[j] *= AB(j, j);
        double bj = b[j];
        int i0 = j - kv > 0 ? j - kv : 0;
        if (bj != 0.0) for (int i = i0; i < j; i++) b[i] -= AB(i, j) * bj;
    }
}
#undef AB
#endif
