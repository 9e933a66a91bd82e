/* eval_many.c - the post-processing of a run: outputs, powers or stored energies at many
   samples in one call.

   void pog_eval_many(int which, int N, const double *T, const double *X, const double *U,
                      const double *W, const double *p, double *out)
       which    0 the outputs y (POG_NY channels, pog_out), 1 the powers P (POG_NPW, W,
                pog_pow), 2 the stored energies (POG_NEN, J, pog_en)
       N        the number of samples; T (N) their times (s)
       X, U, W  the states (POG_N x N), inputs (POG_M x N) and run-time values (POG_NW x N)
                at the samples, row-major: one row per quantity
       p        the parameter vector
       out      out: the k x N values, one row per channel (k as chosen by which)
   Nothing is written when out of memory. */
#include <stdlib.h>
#include "pog_model.h"

void pog_eval_many(int which, int N, const double *T, const double *X, const double *U,
                   const double *W, const double *p, double *out) {
    const int k = which == 0 ? POG_NY : (which == 1 ? POG_NPW : POG_NEN);
    double *buf = (double *)malloc(sizeof(double) * (POG_N + POG_M + POG_NW + (size_t)k + 4));
    if (!buf) return;
    double *x = buf, *u = x + POG_N + 1, *w = u + POG_M + 1, *o = w + POG_NW + 1;
    for (size_t s = 0; s < (size_t)N; s++) {
        for (int i = 0; i < POG_N; i++) x[i] = X[(size_t)i * N + s];
        for (int i = 0; i < POG_M; i++) u[i] = U[(size_t)i * N + s];
        for (int i = 0; i < POG_NW; i++) w[i] = W[(size_t)i * N + s];
        if (which == 0) pog_out(T[s], x, u, p, w, o);
        else if (which == 1) pog_pow(T[s], x, u, p, w, o);
        else pog_en(T[s], x, u, p, w, o);
        for (int i = 0; i < k; i++) out[(size_t)i * N + s] = o[i];
    }
    free(buf);
}
