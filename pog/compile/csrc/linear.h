/* linear.h - the linear solver of one model, and the product with L.

   pog_lin holds the factors of an n x n matrix: the band LU (band_lu.h) of the matrix
   permuted by iperm, or, when `sparse` is set, the sparse LU (sparse_lu.h) of the plan sp
   with values spv. tmp is n doubles of scratch.

       void lin_solve(pog_lin *s, double *b)
           b (n, original order): in, the right-hand side; out, the solution.
       void L_mul_add(const double *lv, const int *lr, const int *lc, const double *x,
                      double *y)
           y += L x for the POG_NL nonzeros lv of L at rows lr, columns lc.

   Internal (static) functions, pasted into each model source; its kernels include this. */
#ifndef POG_LINEAR_H
#define POG_LINEAR_H
#include "pog_model.h"
#include "band_lu.h"
#include "sparse_lu.h"

typedef struct {
    int n, kl, ku, ld;
    const int *iperm;       /* iperm[original index] = position in the band ordering */
    double *ab, *tmp;
    int *piv;
    const int *sp;          /* sparse plan (or NULL) and its values */
    double *spv;
    int sparse;
} pog_lin;

static void lin_solve(pog_lin *s, double *b) {
    if (s->sparse) {
        const int *ip = s->sp + s->sp[11];
        for (int i = 0; i < s->n; i++) s->tmp[ip[i]] = b[i];
        sp_solve(s->sp, s->spv, s->tmp, s->n);
        for (int i = 0; i < s->n; i++) b[i] = s->tmp[ip[i]];
        return;
    }
    for (int i = 0; i < s->n; i++) s->tmp[s->iperm[i]] = b[i];
    band_solve(s->ab, s->piv, s->tmp, s->n, s->kl, s->ku);
    for (int i = 0; i < s->n; i++) b[i] = s->tmp[s->iperm[i]];
}

/* y += L x for the nonzeros lv of L */
static void L_mul_add(const double *lv, const int *lr, const int *lc, const double *x, double *y) {
    for (int k = 0; k < POG_NL; k++) y[lr[k]] += lv[k] * x[lc[k]];
}
#endif
