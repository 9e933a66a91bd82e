/* rodas.h - the interface of the Rosenbrock kernel (rodas.c: Rodas4 or Rodas5P), for the drivers
   that call it (rodas_batch.c): the signature of pog_rodas and the meaning of each of
   its arguments. */
#ifndef POG_RODAS_H
#define POG_RODAS_H

/* the callbacks into Python: inputs and run-time values at t, the user's event
   functions at t; nonzero return: the callback failed */
typedef int (*pog_cb)(double t);

/* Rodas4 (or Rodas5P) from tio[0] towards t_end; its arguments:
       t_end        the end of this call's interval (s)
       tio (2)      in: the start time and the first step size (0: chosen here); out: the
                    time reached and the next step size
       z (N)        in/out: the state and the quadratures (N = n + npw) at tio[0]
       u, w         the inputs (POG_M) and run-time values (POG_NW) the model functions
                    read; uwcb(t) sets them for the time t (NULL: constant in this call)
       evcb, xbuf, gbuf, nuev
                    the user's nuev event functions: evcb(t) writes their values at
                    (t, xbuf) into gbuf, xbuf (n) holding the state (NULL when nuev = 0)
       p            the parameter vector
       iopt         kl, ku (band of E in the ordering iperm), npw, nonautonomous (0 no, 1
                    ∂F/∂t by differences, 2 from the generated pog_dt: ∂F/∂t =
                    L⁻¹ (∂r/∂t − L̇ F)), jac_const, L_const (constant within this call),
                    L_diagonal, max accepted steps in this call, grid output (1) or every
                    step (0), number of internal event functions in use (0 or POG_NEV), kl
                    and ku of L alone in its ordering iperm_L (band positions lpos_L),
                    hold (1: keep the LU of L(t) and of E while L's values repeat, and
                    take L̂F = r where L(t) = L(t0) exactly; 0: refactorise at every stage),
                    the method (0 Rodas4, 1 Rodas5P: rodas_methods.h)
       dopt         rtol, atol, atol of the quadratures, hmax, budget of r evaluations
       iperm, jpos, lpos
                    the band ordering of E and the band storage indices of the Jacobian
                    and L nonzeros (CompiledModel.band_structure())
       lr, lc       rows and columns of the POG_NL nonzeros of L
       evdir, evact the direction (+1 rising, −1 falling, 0 either) and whether it is
                    active (1) of each event function: the internal ones, then the user's
       grid, ngrid, gidx
                    grid output: the output times and, in/out, the index of the next one
       Tout, Zout, cap, count
                    out: the output times (cap) and samples (cap x N, row-major); count,
                    in/out, the number written
       stats (6)    accumulated: r evaluations, Jacobians, accepted steps, rejected steps,
                    LU factorisations, fallbacks of the sparse LU to the band LU
       evout (2)    out, at an event: its time and the index of the event function
       iperm_L, lpos_L
                    the band ordering of L alone and the band indices of its nonzeros
       spl          the sparse LU plan of E (sparse_lu.h; spl[0] = 0: none)
   Returns 0 at t_end, 1 at an event (evout = time, index), 2 output buffer full, 3 step
   limit of this call; -1 step size too small, -2 repeatedly singular E, -3 budget of
   evaluations spent, -4 out of memory, -5 a callback failed. */
int pog_rodas(double t_end, double *tio, double *z, double *u, double *w, pog_cb uwcb,
              pog_cb evcb, double *xbuf, double *gbuf, int nuev, const double *p,
              const int *iopt, const double *dopt, const int *iperm, const int *jpos,
              const int *lpos, const int *lr, const int *lc,
              const double *evdir, const int *evact, const double *grid, int ngrid,
              int *gidx, double *Tout, double *Zout, int cap, int *count, double *stats,
              double *evout, const int *iperm_L, const int *lpos_L, const int *spl);
#endif
