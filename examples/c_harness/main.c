/* Host-side harness for a controller exported by `risefly export`: reads samples from CSV on stdin,
 * one per line, y (RF_M values), y_m (RF_M values) and, for controllers that read them, the
 * reference signals x_m, x_m', x_m'' (RF_NREF values); a first line that is not numeric is a
 * header and skipped. Steps the controller once per line at its exported dt and writes u
 * (RF_M values per line, %.17g) to stdout.
 *
 * Build, for the controller in DIR/risefly_NAME.{h,c}:
 *     cc -std=c99 -O2 -DRF_GENERIC -DRF_HEADER='"risefly_NAME.h"' -IDIR main.c DIR/risefly_NAME.c -lm
 * Exit codes: 0 done, 1 bad parameters, 2 a malformed line (its number on stderr).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef RF_HEADER
#error "define RF_HEADER, e.g. -DRF_HEADER='\"risefly_robust.h\"' (and -DRF_GENERIC)"
#endif
#include RF_HEADER

#define WIDTH (2 * RF_M + RF_NREF)

static int parse(char *line, double *v, int n)
{
    char *p = line, *end;
    int i;
    for (i = 0; i < n; ++i) {
        v[i] = strtod(p, &end);
        if (end == p) return 0;
        p = end;
        while (*p == ',' || *p == ' ' || *p == '\t') ++p;
    }
    return *p == '\0' || *p == '\n' || *p == '\r';
}

int main(void)
{
    static const rf_params P = RF_PARAMS_INIT;
    rf_state S;
    char line[65536];
    double v[WIDTH];
    rf_real y[RF_M], ym[RF_M], ref[RF_NREF + 1], u[RF_M];
    long lineno = 0;
    int i;
    if (rf_init(&P, &S) != 0) {
        fprintf(stderr, "harness: the controller's init refused its parameters\n");
        return 1;
    }
    while (fgets(line, sizeof line, stdin)) {
        ++lineno;
        if (strspn(line, " \t\r\n") == strlen(line)) continue;
        if (!parse(line, v, WIDTH)) {
            if (lineno == 1) continue; /* header */
            fprintf(stderr, "harness: line %ld: expected %d comma-separated numbers\n", lineno, WIDTH);
            return 2;
        }
        for (i = 0; i < RF_M; ++i) {
            y[i] = (rf_real)v[i];
            ym[i] = (rf_real)v[RF_M + i];
        }
        for (i = 0; i < RF_NREF; ++i) ref[i] = (rf_real)v[2 * RF_M + i];
        rf_step(&P, &S, y, ym, RF_NREF ? ref : NULL, u);
        for (i = 0; i < RF_M; ++i) printf(i ? ",%.17g" : "%.17g", (double)u[i]);
        printf("\n");
    }
    return 0;
}
