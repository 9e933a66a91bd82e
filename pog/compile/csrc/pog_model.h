/* pog_model.h - what the generated part of a model source provides to the kernels.

   A model L(t) x' = r(t, x, u, p, w), y = h(t, x, u, p, w) is compiled into one C source
   (pog.compile.sources): its sizes as macros, then this header, then the generated model
   functions, then the kernels. The sizes, #defined before this header:

       POG_N    states x             POG_M    inputs u
       POG_NNZ  nonzeros of ∂r/∂x    POG_NL   nonzeros of L
       POG_NY   outputs y            POG_NPW  power channels P (W)
       POG_NEN  stored energies (J)  POG_NEV  event functions g of control blocks
       POG_NW   run-time values w (time-varying parameters, their derivatives, discrete
                values of control blocks)

   Every model function has the signature
       void f(double t, const double *x, const double *u, const double *p,
              const double *w, double *out)
   with t the time (s), x (POG_N) the state, u (POG_M) the inputs, p the constant
   parameters (order CompiledModel.parameter_names), w (POG_NW) the run-time values, and
   writes into out:
       pog_rhs     r (POG_N)
       pog_jac     the nonzeros of ∂r/∂x (POG_NNZ, pattern CompiledModel.jacobian_pattern)
       pog_L       the nonzeros of L (POG_NL, pattern CompiledModel.L_pattern; reads no x, u)
       pog_out     y (POG_NY)
       pog_pow     P (POG_NPW)
       pog_en      the stored energies (POG_NEN)
       pog_events  g (POG_NEV)
       pog_dt      ∂r/∂t (POG_N), then ∂L/∂t of the nonzeros of L (POG_NL): POG_NDT values
                   (written only when the model reads t explicitly and sympy could
                   differentiate it: CompiledModel.dt_symbolic; else it writes nothing) */
#ifndef POG_MODEL_H
#define POG_MODEL_H
#if !defined(POG_N) || !defined(POG_M) || !defined(POG_NNZ) || !defined(POG_NL) || \
    !defined(POG_NY) || !defined(POG_NPW) || !defined(POG_NEN) || !defined(POG_NEV) || \
    !defined(POG_NW)
#error "pog_model.h: #define the model sizes POG_N ... POG_NW first"
#endif
#define POG_NDT (POG_N + POG_NL)

void pog_rhs(double t, const double *x, const double *u, const double *p, const double *w, double *out);
void pog_jac(double t, const double *x, const double *u, const double *p, const double *w, double *out);
void pog_L(double t, const double *x, const double *u, const double *p, const double *w, double *out);
void pog_out(double t, const double *x, const double *u, const double *p, const double *w, double *out);
void pog_pow(double t, const double *x, const double *u, const double *p, const double *w, double *out);
void pog_en(double t, const double *x, const double *u, const double *p, const double *w, double *out);
void pog_events(double t, const double *x, const double *u, const double *p, const double *w, double *out);
void pog_dt(double t, const double *x, const double *u, const double *p, const double *w, double *out);
#endif
