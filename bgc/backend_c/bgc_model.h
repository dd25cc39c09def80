/* The interface between a generated model (model.c) and the CVODE driver (driver.c). */
#ifndef BGC_MODEL_H
#define BGC_MODEL_H

int bgc_n_states(void);
int bgc_n_params(void);
int bgc_n_inputs(void);
int bgc_n_outputs(void);
int bgc_n_work(void);
int bgc_has_jacobian(void);
/* Half-bandwidths of the Jacobian's sparsity (n-1 when unknown). */
void bgc_bandwidth(int *lower, int *upper);
/* Compute every parameter not marked fixed from its default expression. */
void bgc_param_eval(double *p, const int *fixed);
/* Start values of the states (each a parameter). */
void bgc_initial(const double *p, double *x);
/* dx = f(t, x, p, u); y = outputs when y != NULL. work: Newton start values. Nonzero: failed. */
int bgc_eval(double t, const double *x, const double *p, const double *u, double *dx, double *y, double *work);
/* J = df/dx, column-major n x n. */
int bgc_jac(double t, const double *x, const double *p, const double *u, double *J, double *work);

/* The time loop (driver.c). Returns the number of output rows written.
 * stats: steps, rhs evals, jac evals, lin setups, error test fails, convergence fails,
 * last step (ns), last order. */
int bgc_simulate(const double *p, const double *x0, int n_times, const double *times,
                 double *x_out, double *y_out,
                 const int *in_len, const double *in_t, const double *in_v,
                 double rtol, double atol, double max_step, long max_steps,
                 int *flag, double *t_reached, long *stats, char *msg, int msg_len);
#endif
