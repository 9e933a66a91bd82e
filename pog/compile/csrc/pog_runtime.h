/* pog_runtime.h - the helpers that generated model expressions call.

   The C printer of pog.compile.codegen writes sympy's sign, Heaviside and table lookups
   as calls of these functions; every model source pastes this header before its
   generated functions (pog.compile.sources).

       double pog_sign(double v)       sgn v: 1, 0 or -1
       double pog_heaviside(double v)  H(v): 1 for v > 0, 0 for v < 0, 1/2 at 0
       double pog_interp1(const double *xs, const double *ys, int k, double v)
                                       the piecewise linear interpolant through the k
                                       points (xs[i], ys[i]) (xs increasing) at v, clamped
                                       to ys[0] / ys[k-1] outside [xs[0], xs[k-1]]

   and fmin/fmax inline (the printer writes Min/Max as fmin/fmax, which gcc calls in libm
   unless NaNs are ruled out): the same values as libm's, the other argument for one NaN
   and b for a = b (±0 included), as x86-64's minsd/maxsd give them.                  */
#ifndef POG_RUNTIME_H
#define POG_RUNTIME_H
#include <math.h>
#include <stdlib.h>
#include <string.h>

static inline double pog_fmin(double a, double b) { return b != b ? a : (a < b ? a : b); }
static inline double pog_fmax(double a, double b) { return b != b ? a : (a > b ? a : b); }
#define fmin pog_fmin
#define fmax pog_fmax
static inline double pog_sign(double v) { return (double)((v > 0) - (v < 0)); }
static inline double pog_heaviside(double v) { return v > 0 ? 1.0 : (v < 0 ? 0.0 : 0.5); }
static inline double pog_interp1(const double *xs, const double *ys, int k, double v) {
    /* piecewise linear, clamped at the ends (the table's own extrapolation is generated) */
    if (v <= xs[0]) return ys[0];
    if (v >= xs[k - 1]) return ys[k - 1];
    int lo = 0, hi = k - 1;
    while (hi - lo > 1) { int mid = (lo + hi) / 2; if (xs[mid] <= v) lo = mid; else hi = mid; }
    double s = (v - xs[lo]) / (xs[hi] - xs[lo]);
    return ys[lo] + s * (ys[hi] - ys[lo]);
}
#endif
