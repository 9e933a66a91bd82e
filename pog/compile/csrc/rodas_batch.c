/* rodas_batch.c - K runs of the Rodas4 kernel (rodas.c) in one call, one per parameter
   vector: the batch driver of pog.simulate_batch.

   Each case has its own adaptive step control and is run exactly as the Python driver
   runs a case without events and without callbacks (constant inputs and run-time
   values): repeated calls of pog_rodas of at most iopt[7] accepted steps until it returns
   0 (t_end) or fails. A failing case ends only its own run.

   int pog_rodas_batch(int K, double t0, double t_end, double h0, const double *Z0,
                       const double *U, const double *w0, const double *P, int np_,
                       const int *iopt, const double *dopt, const int *iperm,
                       const int *jpos, const int *lpos, const int *lr, const int *lc,
                       const double *grid, int ngrid, const double *tg, int at0,
                       const int *iperm_L, const int *lpos_L, const int *spl,
                       double *Zout, double *Yout, int with_y, int *status, int *count,
                       double *tend, double *zend, double *stats)
       K, t0, t_end, h0
                the number of cases, the interval (s) and the first step size (0: chosen)
       Z0, U, P the initial states with the quadratures (K x N, N = n + iopt[2]), the
                inputs (K x POG_M) and the parameter vectors (K x np_) of the cases,
                row-major
       w0       the run-time values (POG_NW, the same for every case)
       iopt, dopt, iperm, jpos, lpos, lr, lc, iperm_L, lpos_L, spl
                as for pog_rodas (rodas.c), with grid output (iopt[8] = 1) and no
                internal events (iopt[9] = 0)
       grid, ngrid
                the output times after t0
       tg, at0  all output times (nt = at0 + ngrid): t0 first when at0 = 1
       Zout     out: per case k, Zout[k] (nt x N) the samples (t0's from Z0 when at0)
       Yout, with_y
                out when with_y: Yout[k] (nt x POG_NY) the outputs at the samples
       status   out: status[k] 0, or pog_rodas' failure code
       count    out: count[k] the samples written
       tend, zend
                out: tend[k] and zend[k] (N) the time and state reached
       stats    out: stats[k] (6) as pog_rodas' (accumulated; zero them first)
   Returns the number of failed cases, or -4 when out of memory. */
#include <stdlib.h>
#include <string.h>
#include "pog_model.h"
#include "rodas.h"

int pog_rodas_batch(int K, double t0, double t_end, double h0, const double *Z0,
                    const double *U, const double *w0, const double *P, int np_,
                    const int *iopt, const double *dopt, const int *iperm, const int *jpos,
                    const int *lpos, const int *lr, const int *lc, const double *grid,
                    int ngrid, const double *tg, int at0, const int *iperm_L,
                    const int *lpos_L, const int *spl, double *Zout, double *Yout,
                    int with_y, int *status, int *count, double *tend, double *zend,
                    double *stats) {
    const int N = POG_N + iopt[2], nt = at0 + ngrid, cap = ngrid > 0 ? ngrid : 1;
    double *mem = (double *)malloc(sizeof(double) *
        ((size_t)POG_M + POG_NW + POG_N + POG_NY + (size_t)cap + 10));
    if (!mem) return -4;
    double *u = mem, *w = u + POG_M + 1, *xbuf = w + POG_NW + 1, *Tout = xbuf + POG_N + 1;
    double gbuf[1] = {0.0}, evdir[1] = {0.0}, evout[2] = {0.0, 0.0};
    int evact[1] = {0};
    int nfail = 0;
    for (int k = 0; k < K; k++) {
        const double *p = P + (size_t)k * np_;
        double *Zk = Zout + (size_t)k * nt * N, *z = zend + (size_t)k * N;
        double tio[2] = {t0, h0};
        int gidx = 0, cnt = 0, s;
        memcpy(u, U + (size_t)k * POG_M, sizeof(double) * POG_M);
        memcpy(w, w0, sizeof(double) * POG_NW);
        memcpy(z, Z0 + (size_t)k * N, sizeof(double) * N);
        if (at0) memcpy(Zk, z, sizeof(double) * N);
        do {
            s = pog_rodas(t_end, tio, z, u, w, NULL, NULL, xbuf, gbuf, 0, p, iopt, dopt,
                          iperm, jpos, lpos, lr, lc, evdir, evact, grid, ngrid, &gidx, Tout,
                          Zk + (size_t)at0 * N, cap, &cnt, stats + (size_t)k * 6, evout,
                          iperm_L, lpos_L, spl);
        } while (s == 3);
        status[k] = s;
        count[k] = at0 + cnt;
        tend[k] = tio[0];
        if (s != 0) nfail++;
        if (with_y && POG_NY > 0) {
            double *Yk = Yout + (size_t)k * nt * POG_NY;
            for (int j = 0; j < at0 + cnt; j++)
                pog_out(tg[j], Zk + (size_t)j * N, u, p, w, Yk + (size_t)j * POG_NY);
        }
    }
    free(mem);
    return nfail;
}
