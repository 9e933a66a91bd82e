/* rodas.c - Rodas4 and Rodas5P: adaptive Rosenbrock methods for L(t) x' = r(t, x, u, p, w),
   with events and dense output.

   Method: Hairer & Wanner, Solving ODEs II, §IV.7: L-stable, stiffly accurate, exact
   Jacobian, one LU of E = L/(h γ) − ∂r/∂x per step; the coefficients of Rodas4 (their code
   RODAS, order 4 with an embedded order-3 solution, 6 stages) or of Rodas5P (Steinebach
   2023, order 5 with an embedded order 4, 8 stages): rodas_methods.h, chosen by iopt[13].
   With the stage increments k_i (all at (t0, x0)):
       E k_i = L̂ F(t0 + α_i h, x0 + Σ_j a_ij k_j) + L0 Σ_j (c_ij / h) k_j + γ_i h L0 ∂F/∂t,
   where F = L(t)⁻¹ r and L̂ F = r when L is constant. x1 = x0 + Σ a_sj k_j + k_s and the
   error estimate is k_s (weighted RMS norm, atol + rtol max(|x0|, |x1|)); the step size
   follows Gustafsson's predictive controller (exponent 1/(q+1), q the embedded order).
   Quadratures q' = P(t, x) (powers, for the energy balance) follow each accepted step on
   the dense output (quad_at), by Simpson's rule for Rodas4 and by the 4-point
   Gauss–Lobatto rule (order 6) for Rodas5P, whose longer steps Simpson's rule would
   not integrate to the accuracy of the states: they need no stages and take no part in
   the step size control.
   Dense output: x(t0 + θh) = (1−θ) x0 + θ (x1 + (1−θ)(d2 + θ d3)) for Rodas4,
   (1−θ) x0 + θ (x1 + (1−θ)(d2 + θ (d3 + θ d4))) for Rodas5P.
   Events: sign changes of the active event functions between accepted steps, located by
   the Illinois method on the dense output; the run stops just past the zero.
   Linear algebra: E as a band in the ordering iperm (band_lu.h), or the sparse LU of the
   plan spl (sparse_lu.h) with a fallback to the band LU; a full L(t) at the stage times
   in its own, narrower band ordering iperm_L.

   The signature of pog_rodas and the meaning of each argument: rodas.h. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "pog_model.h"
#include "band_lu.h"
#include "sparse_lu.h"
#include "linear.h"
#include "rodas.h"
#include "rodas_methods.h"

/* what the stage evaluations share */
typedef struct {
    double *u, *w;
    pog_cb uwcb;
    const double *p;
    int L_const, L_diag;
    const int *lr, *lc;
    const double *lv0;   /* L at the step start t0 */
    double *lvt;         /* L at the time t_L (values) */
    double *lvh;         /* the values whose LU SL holds (L_lu) */
    pog_lin *SL;         /* for L(t) solves when L is not constant: L's own band ordering */
    const int *lposL;    /* band positions of the L nonzeros in SL */
    double *nfev;
    int failed;
    int L_ok;            /* lvt holds L(t_L) */
    int L_lu;            /* SL holds the LU of lvh = L(t_lu) */
    int hold;            /* keep the LUs while L's values repeat (iopt[12]) */
    double t_L, t_lu, t0;
} pog_ctx;

static void uw_at(pog_ctx *c, double t) {
    if (c->uwcb && c->uwcb(t)) c->failed = 1;
}

/* L(t)'s values in lvt, kept while t repeats: t + h is the time of the last two stages
   and the start of the next step. Run-time values are functions of t within one kernel
   call. */
static void L_values(pog_ctx *c, double t) {
    if (c->L_ok && c->t_L == t) return;
    pog_L(t, 0, 0, c->p, c->w, c->lvt);
    c->L_ok = 1; c->t_L = t;
}

/* L(t) and, for a full L, its band LU in its own (usually much narrower) ordering: kept
   while t repeats, and with hold while L's values repeat (a gear ratio from a time table
   is constant on most of a cycle). Returns 1 if singular. */
static int L_at(pog_ctx *c, double t) {
    L_values(c, t);
    if (c->L_diag) return 0;
    if (c->L_lu && (c->hold ? !memcmp(c->lvh, c->lvt, sizeof(double) * POG_NL)
                            : c->t_lu == t)) return 0;
    pog_lin *S = c->SL;
    c->L_lu = 0;
    memset(S->ab, 0, sizeof(double) * (size_t)S->ld * S->n);
    for (int k = 0; k < POG_NL; k++) S->ab[c->lposL[k]] += c->lvt[k];
    if (band_factor(S->ab, S->piv, S->n, S->kl, S->ku)) { c->failed = 2; return 1; }
    memcpy(c->lvh, c->lvt, sizeof(double) * POG_NL);
    c->L_lu = 1; c->t_lu = t;
    return 0;
}

/* b ← L(t_L)⁻¹ b */
static void L_solve(pog_ctx *c, double *b) {
    if (c->L_diag) { for (int k = 0; k < POG_NL; k++) b[c->lr[k]] /= c->lvt[k]; }
    else lin_solve(c->SL, b);
}

/* out = L̂ F(t, x): r when L is constant or t = t0, else L0 L(t)⁻¹ r; q = P(t, x) */
static void eval_F(pog_ctx *c, double t, const double *x, double *out, double *q, int npw,
                   double *tmp) {
    uw_at(c, t);
    pog_rhs(t, x, c->u, c->p, c->w, out);
    if (npw) pog_pow(t, x, c->u, c->p, c->w, q);
    c->nfev[0] += 1;
    if (c->L_const || t == c->t0) return;
    const int n = POG_N;
    L_values(c, t);
    /* L(t) = L(t0) exactly: L0 L(t)⁻¹ r is r, no LU or solve */
    if (c->hold && !memcmp(c->lvt, c->lv0, sizeof(double) * POG_NL)) return;
    if (L_at(c, t)) return;
    L_solve(c, out);
    memset(tmp, 0, sizeof(double) * n);
    L_mul_add(c->lv0, c->lr, c->lc, out, tmp);
    memcpy(out, tmp, sizeof(double) * n);
}

static double pog_max(double a, double b) { return a > b ? a : b; }
static double pog_min(double a, double b) { return a < b ? a : b; }

static int crossed(double g0, double g1, double dir) {
    if (dir > 0) return g0 < 0 && g1 >= 0;
    if (dir < 0) return g0 > 0 && g1 <= 0;
    return (g0 < 0 && g1 >= 0) || (g0 > 0 && g1 <= 0);
}

/* Q(t0 + θh) for the quadratures (out[n..n+npw)): Q0 + h ∫₀^θ of the polynomial through
   the powers at the nodes. pb NULL: the parabola through (0, P0), (1/2, Pa), (1, P1) (θ = 1
   is Simpson's rule); else the cubic through (0, P0), (θa, Pa), (θb, Pb), (1, P1) with the
   Lobatto nodes θa,b = (1 ∓ 1/√5)/2 (θ = 1 is the 4-point Gauss–Lobatto rule, weights
   1/12, 5/12, 5/12, 1/12): w_k(θ) = ∫₀^θ ℓ_k, ℓ_k the Lagrange basis of node k. */
static void quad_at(double th, double h, int n, int npw, const double *y0, const double *p0,
                    const double *pa, const double *pb, const double *p1, double *out) {
    const double t2 = th * th, t3 = t2 * th;
    if (!pb) {
        const double w0 = h * (2.0 / 3.0 * t3 - 1.5 * t2 + th);
        const double wm = h * (-4.0 / 3.0 * t3 + 2.0 * t2);
        const double w1 = h * (2.0 / 3.0 * t3 - 0.5 * t2);
        for (int i = 0; i < npw; i++)
            out[n + i] = y0[n + i] + w0 * p0[i] + wm * pa[i] + w1 * p1[i];
        return;
    }
    const double t4 = t3 * th;
    const double w0 = h * (th - 3.0 * t2 + 10.0 / 3.0 * t3 - 1.25 * t4);
    const double wa = h * (4.0450849718747371 * t2 - 6.4235032770828076 * t3
                           + 2.7950849718747371 * t4);
    const double wb = h * (-1.5450849718747371 * t2 + 4.7568366104161409 * t3
                           - 2.7950849718747371 * t4);
    const double w1 = h * (0.5 * t2 - 5.0 / 3.0 * t3 + 1.25 * t4);
    for (int i = 0; i < npw; i++)
        out[n + i] = y0[n + i] + w0 * p0[i] + wa * pa[i] + wb * pb[i] + w1 * p1[i];
}

/* out = base + Σ_{j<m} c_j k_j (base NULL: the sum alone), divided by div unless div = 0:
   one pass with the terms summed left to right as the method's formulas write them (the
   rounding of the unrolled code), for m = 1..POG_RODAS_MAXS */
#define POG_K1 c[0] * k[0][l]
#define POG_K2 POG_K1 + c[1] * k[1][l]
#define POG_K3 POG_K2 + c[2] * k[2][l]
#define POG_K4 POG_K3 + c[3] * k[3][l]
#define POG_K5 POG_K4 + c[4] * k[4][l]
#define POG_K6 POG_K5 + c[5] * k[5][l]
#define POG_K7 POG_K6 + c[6] * k[6][l]
#define POG_K8 POG_K7 + c[7] * k[7][l]
#define POG_COMB(SUM)                                                                  \
    do {                                                                               \
        if (base) for (int l = 0; l < n; l++) out[l] = base[l] + SUM;                  \
        else if (div != 0.0) for (int l = 0; l < n; l++) out[l] = (SUM) / div;         \
        else for (int l = 0; l < n; l++) out[l] = SUM;                                 \
    } while (0)
static void lin_comb(int n, double *out, const double *base, const double *c,
                     double *const *k, int m, double div) {
    switch (m) {
    case 1: POG_COMB(POG_K1); break;
    case 2: POG_COMB(POG_K2); break;
    case 3: POG_COMB(POG_K3); break;
    case 4: POG_COMB(POG_K4); break;
    case 5: POG_COMB(POG_K5); break;
    case 6: POG_COMB(POG_K6); break;
    case 7: POG_COMB(POG_K7); break;
    default: POG_COMB(POG_K8); break;
    }
}
#undef POG_COMB
#undef POG_K1
#undef POG_K2
#undef POG_K3
#undef POG_K4
#undef POG_K5
#undef POG_K6
#undef POG_K7
#undef POG_K8

/* dense output of the last step at θ into out (n values; d4 NULL: Rodas4's cubic) */
static void dense_at(double th, int n, const double *y0, const double *y1, const double *d2,
                     const double *d3, const double *d4, double *out) {
    if (!d4) {
        for (int i = 0; i < n; i++)
            out[i] = (1 - th) * y0[i] + th * (y1[i] + (1 - th) * (d2[i] + th * d3[i]));
    } else {
        for (int i = 0; i < n; i++)
            out[i] = (1 - th) * y0[i]
                + th * (y1[i] + (1 - th) * (d2[i] + th * (d3[i] + th * d4[i])));
    }
}

/* all event functions (internal ones, then the user's through evcb) at (t, x) */
static void eval_g(pog_ctx *c, double t, const double *x, pog_cb evcb, double *xbuf,
                   const double *gbuf, int nint, int nuev, double *g) {
    uw_at(c, t);
    if (nint) pog_events(t, x, c->u, c->p, c->w, g);
    if (nuev) {
        memcpy(xbuf, x, sizeof(double) * POG_N);
        if (evcb(t)) c->failed = 1;
        for (int k = 0; k < nuev; k++) g[nint + k] = gbuf[k];
    }
}

int pog_rodas(double t_end, double *tio, double *z, double *u, double *w, pog_cb uwcb,
              pog_cb evcb, double *xbuf, double *gbuf, int nuev, const double *p,
              const int *iopt, const double *dopt, const int *iperm, const int *jpos,
              const int *lpos, const int *lr, const int *lc,
              const double *evdir, const int *evact, const double *grid, int ngrid,
              int *gidx, double *Tout, double *Zout, int cap, int *count, double *stats,
              double *evout, const int *iperm_L, const int *lpos_L, const int *spl) {
    const double SAFE = 0.9, FACMIN = 0.2, FACMAX = 6.0, EPS = 2.220446049250313e-16;
    const int n = POG_N, kl = iopt[0], ku = iopt[1], npw = iopt[2], nonauto = iopt[3];
    const int jac_const = iopt[4], L_const = iopt[5], L_diag = iopt[6], max_acc = iopt[7];
    const int grid_mode = iopt[8], nint = iopt[9], klL = iopt[10], kuL = iopt[11];
    const pog_rosenbrock *M = iopt[13] == 1 ? &POG_RODAS5P : &POG_RODAS4;
    const int ns = M->s, na = M->na;
    const int N = n + npw, ld = 2 * kl + ku + 1, nev = nint + nuev, ldL = 2 * klL + kuL + 1;
    const double rtol = dopt[0], atol = dopt[1], hmax = dopt[3];
    const double budget = dopt[4];
    int status = 0;
    size_t nd = (size_t)ld * n + (L_const || L_diag ? 0 : (size_t)ldL * n) + 25 * (size_t)N
        + 3 * (size_t)n + 4 * (size_t)POG_NL + POG_NNZ + POG_NDT
        + 3 * (size_t)nev + (spl[0] ? (size_t)sp_size(spl, n) : 0) + 4 * (size_t)npw + 16;
    double *mem = (double *)calloc(nd, sizeof(double));
    int *piv = (int *)malloc(sizeof(int) * 2 * (size_t)(n + 1));
    if (!mem || !piv) { free(mem); free(piv); return -4; }
    double *q = mem;
    pog_lin S = {n, kl, ku, ld, iperm, q, NULL, piv}; q += (size_t)ld * n;
    pog_lin SLt = {n, klL, kuL, ldL, iperm_L, NULL, NULL, piv + n + 1};
    if (!(L_const || L_diag)) { SLt.ab = q; q += (size_t)ldL * n; }
    S.tmp = q; q += 2 * (size_t)n; SLt.tmp = q; q += n;  /* sp_factor: 2n of scratch */
    double *y0 = q; q += N; double *y1 = q; q += N; double *ys = q; q += N;
    double *dy1 = q; q += N; double *dy = q; q += N; double *fx = q; q += N;
    double *kk[POG_RODAS_MAXS];
    for (int i = 0; i < POG_RODAS_MAXS; i++) { kk[i] = q; q += N; }
    double *k1 = kk[0];
    double *cs = q; q += N; double *d2 = q; q += N;
    double *d3 = q; q += N; double *d4 = q; q += N; double *tmpn = q; q += N;
    double *ftmp = q; q += N; double *g0 = q; q += nev + 1; double *g1 = q; q += nev + 1;
    double *gt = q; q += nev + 1;
    double *lv0 = q; q += POG_NL; double *lvt = q; q += POG_NL;
    double *lvh = q; q += POG_NL; double *lvp = q; q += POG_NL;
    double *jv = q; q += POG_NNZ;
    double *dtv = q; q += POG_NDT;
    double *pq0 = q; q += npw; double *pqm = q; q += npw; double *pq1 = q; q += npw;
    double *pqb = q; q += npw;  /* Rodas5P's second interior node */
    int p0_ok = 0;  /* pq0 = P(t, y0) */
    const int spon = spl[0] > 0;
    if (spon) { S.sp = spl; S.spv = q; q += sp_size(spl, n); }
    (void)q;
    if (M->nd < 3) d4 = NULL;
    if (!M->lobatto) pqb = NULL;
    const int hold = iopt[12];
    pog_ctx c = {u, w, uwcb, p, L_const, L_diag, lr, lc, lv0, lvt, lvh, &SLt, lpos_L,
                 &stats[0], 0, 0, 0, hold, 0.0, 0.0, 0.0};
    double t = tio[0], h = tio[1];
    const double span = fabs(t_end - t);
    memcpy(y0, z, sizeof(double) * N);
    if (!(h > 0)) h = 1e-6 * pog_max(span, 1e-300);
    h = pog_min(h, hmax);
    int have_jac = 0, have_lu = 0, reject = 0, nacc_call = 0, nsing = 0, last = 0;
    double h_lu = -1.0, hacc = 0.0, erracc = 1.0;
    double hopt = h;
    uw_at(&c, t);
    pog_L(t, 0, 0, p, w, lv0);
    c.t0 = t;
    if (nev) eval_g(&c, t, y0, evcb, xbuf, gbuf, nint, nuev, g0);
    if (c.failed) { status = -5; goto out; }
    while (1) {
        if (t >= t_end) { status = 0; break; }
        if (!grid_mode && *count + 2 > cap) { status = 2; break; }
        if (nacc_call >= max_acc) { status = 3; break; }
        if (stats[0] > budget) { status = -3; break; }
        double hmin = 10.0 * EPS * pog_max(fabs(t), fabs(t_end));
        if (h <= hmin) { status = -1; break; }
        last = 0;
        hopt = h;
        if (t + 1.0001 * h >= t_end) { h = t_end - t; last = 1; }
        if (!reject) {
            /* Jacobian, L and the powers P at the step start; ∂F/∂t */
            uw_at(&c, t);
            if (!jac_const || !have_jac) {
                pog_jac(t, y0, u, p, w, jv);
                stats[1] += 1;
                have_jac = 1;
                have_lu = 0;
            }
            if (!L_const) {
                /* E = L0/(hγ) − J keeps its LU while L0 and J repeat (a constant
                   Jacobian, L constant on a segment) */
                memcpy(lvp, lv0, sizeof(double) * POG_NL);
                pog_L(t, 0, 0, p, w, lv0);
                if (!hold || memcmp(lvp, lv0, sizeof(double) * POG_NL)) have_lu = 0;
            }
            c.t0 = t;
            eval_F(&c, t, y0, dy1, NULL, 0, ftmp);
            if (npw && !p0_ok) { pog_pow(t, y0, u, p, w, pq0); p0_ok = 1; }
            if (nonauto == 2) {
                /* L0 ∂F/∂t = ∂r/∂t − L̇ L0⁻¹ r at (t0, x0); dy1 = r there */
                pog_dt(t, y0, u, p, w, dtv);
                memcpy(fx, dtv, sizeof(double) * n);
                int L_moves = !L_const;
                if (L_moves && hold) {  /* L̇ = 0 (a flat segment of a table): no term */
                    L_moves = 0;
                    for (int k = 0; k < POG_NL; k++) if (dtv[n + k] != 0.0) { L_moves = 1; break; }
                }
                if (L_moves && !L_at(&c, t)) {
                    memcpy(ftmp, dy1, sizeof(double) * n);
                    L_solve(&c, ftmp);
                    for (int k = 0; k < POG_NL; k++) fx[lr[k]] -= dtv[n + k] * ftmp[lc[k]];
                }
            } else if (nonauto) {
                /* one-sided (a restart sits on a kink of the inputs), second order, with
                   a step tied to h: inputs given as Python functions carry rounding noise
                   (~1e-11 relative, from their own differences) that a sqrt(eps) step
                   would amplify into the stages */
                double delt = pog_max(1e-3 * h, sqrt(EPS) * pog_max(1e-5, fabs(t)));
                eval_F(&c, t + delt, y0, fx, NULL, 0, ftmp);
                eval_F(&c, t + 2 * delt, y0, k1, NULL, 0, ftmp);
                for (int i = 0; i < n; i++) fx[i] = (4 * fx[i] - 3 * dy1[i] - k1[i]) / (2 * delt);
            }
            if (c.failed) { status = c.failed == 2 ? -2 : -5; break; }
        }
        const double fac = 1.0 / (h * M->gamma);
        if (!have_lu || h != h_lu) {
            stats[4] += 1;
            S.sparse = 0;
            if (spon) {
                const int *sj = spl + spl[9], *sl = spl + spl[10];
                memset(S.spv, 0, sizeof(double) * (size_t)spl[0]);
                for (int k = 0; k < POG_NL; k++) S.spv[sl[k]] += fac * lv0[k];
                for (int k = 0; k < POG_NNZ; k++) S.spv[sj[k]] -= jv[k];
                S.sparse = !sp_factor(spl, S.spv, n, S.tmp);
                if (!S.sparse) stats[5] += 1;
            }
            if (!S.sparse) {
                memset(S.ab, 0, sizeof(double) * (size_t)ld * n);
                for (int k = 0; k < POG_NL; k++) S.ab[lpos[k]] += fac * lv0[k];
                for (int k = 0; k < POG_NNZ; k++) S.ab[jpos[k]] -= jv[k];
            }
            if (!S.sparse && band_factor(S.ab, S.piv, n, kl, ku)) {
                have_lu = 0;
                if (++nsing >= 6) { status = -2; break; }
                h *= 0.5; reject = 1; continue;
            }
            have_lu = 1; h_lu = h;
        }
        /* the stages: k_i = E⁻¹ (L̂ F_i + hγ_i L0 ∂F/∂t + L0 cs), cs = Σ_j (c_ij/h) k_j;
           stage i ≥ na evaluates at the previous stage's point plus k_(i−1) (sums in the
           order of the method's formulas: Rodas4's rounding is that of its code) */
        for (int i = 0; i < ns; i++) {
            double *K = kk[i];
            const double *F = dy1;
            if (i > 0) {
                if (i < na) lin_comb(n, ys, y0, M->a[i], kk, i, 0.0);
                else {
                    const double *kp = kk[i - 1];
                    for (int l = 0; l < n; l++) ys[l] += kp[l];
                }
                eval_F(&c, i < na ? t + M->alpha[i] * h : t + h, ys, dy, NULL, 0, ftmp);
                F = dy;
                const double *ci = M->c[i];
                if (i == 1) for (int l = 0; l < n; l++) cs[l] = (ci[0] / h) * k1[l];
                else lin_comb(n, cs, NULL, ci, kk, i, h);
            }
            const double hd = nonauto ? h * M->gm[i] : 0.0;
            if (hd != 0.0) for (int l = 0; l < n; l++) K[l] = F[l] + hd * fx[l];
            else memcpy(K, F, sizeof(double) * n);
            if (i > 0) L_mul_add(lv0, lr, lc, cs, K);
            lin_solve(&S, K);
        }
        const double *kerr = kk[ns - 1];
        if (c.failed) { status = c.failed == 2 ? -2 : -5; break; }
        double err = 0.0;
        for (int i = 0; i < n; i++) {
            y1[i] = ys[i] + kerr[i];
            double sk = atol + rtol * pog_max(fabs(y0[i]), fabs(y1[i]));
            double e = kerr[i] / sk;
            err += e * e;
        }
        err = sqrt(err / n);
        if (!isfinite(err)) err = 1e10;
        double f = pog_max(1.0 / FACMAX, pog_min(1.0 / FACMIN, pow(err, M->expo) / SAFE));
        double hnew = h / f;
        if (err <= 1.0) {
            /* accepted; predictive controller of Gustafsson */
            if (hacc > 0) {
                double fg = (hacc / h) * pow(err * err / erracc, M->expo) / SAFE;
                fg = pog_max(1.0 / FACMAX, pog_min(1.0 / FACMIN, fg));
                f = pog_max(f, fg);
                hnew = h / f;
            }
            hacc = h; erracc = pog_max(1e-2, err);
            for (int r = 0; r < M->nd; r++) {
                double *dr = r == 0 ? d2 : r == 1 ? d3 : d4;
                /* Rodas4's reads k1..k5 */
                lin_comb(n, dr, NULL, M->d[r], kk, M->nd < 3 ? ns - 1 : ns, 0.0);
            }
            double t1 = last ? t_end : t + h;
            if (npw) {
                /* the quadratures Q' = P: Simpson's (Lobatto's) rule on the dense output
                   over the step, and within it the integral of the parabola (cubic) through
                   P at the nodes (grid points, events) */
                const double tha = pqb ? 0.27639320225002106 : 0.5;
                dense_at(tha, n, y0, y1, d2, d3, d4, tmpn);
                uw_at(&c, t + tha * h);
                pog_pow(t + tha * h, tmpn, u, p, w, pqm);
                if (pqb) {
                    const double thb = 0.7236067977499789;
                    dense_at(thb, n, y0, y1, d2, d3, d4, tmpn);
                    uw_at(&c, t + thb * h);
                    pog_pow(t + thb * h, tmpn, u, p, w, pqb);
                }
                uw_at(&c, t1);
                pog_pow(t1, y1, u, p, w, pq1);
                quad_at(1.0, h, n, npw, y0, pq0, pqm, pqb, pq1, y1);
            }
            double th_stop = 1.0;
            int fired = -1;
            if (nev) {
                eval_g(&c, t1, y1, evcb, xbuf, gbuf, nint, nuev, g1);
                for (int k = 0; k < nev; k++) {
                    if (!evact[k] || !crossed(g0[k], g1[k], evdir[k])) continue;
                    /* Illinois on θ ∈ [lo, hi], g(lo) of the old sign, g(hi) of the new */
                    double lo = 0.0, hi = 1.0, glo = g0[k], ghi = g1[k];
                    int side = 0;
                    for (int it = 0; it < 100 && (hi - lo) * h > 4 * EPS * pog_max(1.0, fabs(t1)); it++) {
                        double th = (ghi != glo) ? (lo * ghi - hi * glo) / (ghi - glo) : 0.5 * (lo + hi);
                        if (!(th > lo && th < hi)) th = 0.5 * (lo + hi);
                        dense_at(th, n, y0, y1, d2, d3, d4, tmpn);
                        eval_g(&c, t + th * h, tmpn, evcb, xbuf, gbuf, nint, nuev, gt);
                        double gm = gt[k];
                        if (crossed(glo, gm, evdir[k]) || gm == 0.0) {
                            hi = th; ghi = gm;
                            if (side == 1) glo *= 0.5;
                            side = 1;
                        } else {
                            lo = th; glo = gm;
                            if (side == -1) ghi *= 0.5;
                            side = -1;
                        }
                    }
                    if (hi < th_stop) { th_stop = hi; fired = k; }
                    else if (fired < 0) { fired = k; }
                }
                if (c.failed) { status = -5; break; }
            }
            double tlim = fired >= 0 ? (th_stop >= 1.0 ? t1 : t + th_stop * h) : t1;
            if (fired >= 0 && th_stop < 1.0) {
                dense_at(th_stop, n, y0, y1, d2, d3, d4, ys);
                quad_at(th_stop, h, n, npw, y0, pq0, pqm, pqb, pq1, ys);
            } else memcpy(ys, y1, sizeof(double) * N);
            /* output */
            if (grid_mode) {
                while (*gidx < ngrid && grid[*gidx] <= tlim) {
                    double tg = grid[*gidx];
                    double *dst = Zout + (size_t)(*count) * N;
                    if (tg == tlim) memcpy(dst, ys, sizeof(double) * N);
                    else {
                        double th = (tg - t) / h;
                        dense_at(th, n, y0, y1, d2, d3, d4, dst);
                        quad_at(th, h, n, npw, y0, pq0, pqm, pqb, pq1, dst);
                    }
                    Tout[*count] = tg;
                    (*count)++; (*gidx)++;
                }
            } else {
                Tout[*count] = tlim;
                memcpy(Zout + (size_t)(*count) * N, ys, sizeof(double) * N);
                (*count)++;
            }
            stats[2] += 1;
            nacc_call++;
            memcpy(y0, ys, sizeof(double) * N);
            /* P at the new step start is P(t1, y1) unless an event cut the step */
            p0_ok = npw && tlim == t1 && !(fired >= 0 && th_stop < 1.0);
            if (p0_ok) memcpy(pq0, pq1, sizeof(double) * npw);
            t = tlim;
            if (hnew > hmax) hnew = hmax;
            if (reject && hnew > h) hnew = h;
            reject = 0; nsing = 0;
            h = hnew;
            if (fired >= 0) {
                evout[0] = tlim; evout[1] = fired;
                status = 1;
                break;
            }
            if (nev) memcpy(g0, g1, sizeof(double) * nev);
            if (last) { t = t_end; h = pog_max(h, hopt); }
        } else {
            reject = 1;
            stats[3] += 1;
            h = hnew;
        }
    }
out:
    tio[0] = t; tio[1] = h;
    memcpy(z, y0, sizeof(double) * N);
    free(mem); free(piv);
    return status;
}
