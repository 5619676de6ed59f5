/* A closed loop around an exported controller, for verification on the host only (not exported):
 * the compiled engine's loop (risefly.engine.kernel.run_loop) for forward Euler with one step per
 * sample, no actuator limits, no additive disturbance -- the Table 7.2 set-up. The plant arrives
 * in the engine's flat form: A, B, C, the nonlinear terms (state, of, function code, coefficient)
 * and the 1-cos gust of (2.9). Plant and reference model are integrated in double; the controller
 * runs in its exported precision. Compile with -DRF_GENERIC -DRF_HEADER='"risefly_NAME.h"'.
 */
#include <math.h>
#include <stddef.h>
#include RF_HEADER

#define RF_LOOP_MAX_N 64

static double row(const double *Mx, int i, int cols, const double *v)
{
    double acc = 0.0;
    int j;
    for (j = 0; j < cols; ++j) acc += Mx[i * cols + j] * v[j];
    return acc;
}

static double nl(long code, double v)
{
    switch (code) {
    case 1: return sin(v);
    case 2: return cos(v);
    case 3: return tanh(v);
    case 4: return v * v;
    case 5: return v * v * v;
    default: return v;
    }
}

/* Returns the number of samples recorded (nsteps + 1 unless a signal left |.| <= bound). */
long rf_closed_loop(const rf_params *P, rf_state *S, int n, int m, int q, long nsteps, double dt, double bound,
    const double *A, const double *B, const double *C, const double *Am, const double *Bm, int nnl,
    const long *nl_state, const long *nl_of, const long *nl_fun, const double *nl_coef, const double *gvec,
    const double *gpar, const double *um, double *x, double *xm, double *Y, double *YM, double *U)
{
    double sig[3 * RF_LOOP_MAX_N], dx[RF_LOOP_MAX_N], dxm[RF_LOOP_MAX_N], umd[RF_LOOP_MAX_N], e[RF_M];
    rf_real yr[RF_M], ymr[RF_M], refr[RF_NREF + 1], ur[RF_M];
    double d_g = 0.0, inv_dt = 1.0 / dt;
    int i, j, gust_on = gpar[0] != 0.0;
    long k, t_;
    if (n > RF_LOOP_MAX_N || m != RF_M) return -1;
    for (k = 0; k <= nsteps; ++k) {
        double t = (double)k * dt, ddg = 0.0;
        const double *u0 = um + k * q, *up = um + (k > 0 ? k - 1 : 0) * q;
        for (i = 0; i < m; ++i) {
            Y[k * m + i] = row(C, i, n, x);
            YM[k * m + i] = row(C, i, n, xm);
            e[i] = Y[k * m + i] - YM[k * m + i];
            yr[i] = (rf_real)Y[k * m + i];
            ymr[i] = (rf_real)YM[k * m + i];
        }
        (void)e;
        for (i = 0; i < n; ++i) {
            sig[i] = xm[i];
            sig[n + i] = row(Am, i, n, xm) + row(Bm, i, q, u0);
        }
        for (j = 0; j < q; ++j) umd[j] = (u0[j] - up[j]) * inv_dt;
        for (i = 0; i < n; ++i) sig[2 * n + i] = row(Am, i, n, sig + n) + row(Bm, i, q, umd);
        for (i = 0; i < RF_NREF; ++i) refr[i] = (rf_real)sig[i];
        rf_step(P, S, yr, ymr, RF_NREF ? refr : NULL, ur);
        for (i = 0; i < m; ++i) {
            U[k * m + i] = (double)ur[i];
            if (!(fabs(U[k * m + i]) <= bound)) return k + 1;
        }
        if (k == nsteps) break;
        for (i = 0; i < n; ++i) {
            dx[i] = row(A, i, n, x) + row(B, i, m, U + k * m);
            dxm[i] = sig[n + i];
        }
        for (t_ = 0; t_ < nnl; ++t_) dx[nl_state[t_]] += nl_coef[t_] * nl(nl_fun[t_], x[nl_of[t_]]);
        if (gust_on) {
            double H = gpar[2];
            if (d_g >= 0.0 && d_g <= 2.0 * H) {
                double shape = gpar[1] / (2.0 * gpar[3]) * (1.0 - cos(3.14159265358979323846 * d_g / H));
                for (i = 0; i < n; ++i) dx[i] += shape * gvec[i];
            }
            if (t >= gpar[4]) ddg = gpar[6] + x[(long)gpar[5]];
        }
        for (i = 0; i < n; ++i) {
            x[i] += dt * dx[i];
            xm[i] += dt * dxm[i];
            if (!(fabs(x[i]) <= bound)) return k + 1;
        }
        d_g += dt * ddg;
    }
    return nsteps + 1;
}
