/*
 * Minimal test support for the C unit tests: checks with messages, and a
 * reader for the plain-text twins of the shared vectors (the tests/vectors .txt files,
 * written by scripts/gen_vectors.py). Test code may do I/O; the library may not.
 */
#ifndef FTK_TEST_H
#define FTK_TEST_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "flatrack.h"

static int ftk_test_failures = 0;

#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            ++ftk_test_failures;                                                     \
        }                                                                            \
    } while (0)

#define CHECK_STATUS(expr, expected)                                                              \
    do {                                                                                          \
        ftk_status got_ = (expr);                                                                 \
        if (got_ != (expected)) {                                                                 \
            fprintf(stderr, "%s:%d: %s returned %d (%s), expected %d\n", __FILE__, __LINE__, #expr, \
                    (int)got_, ftk_status_string(got_), (int)(expected));                         \
            ++ftk_test_failures;                                                                  \
        }                                                                                         \
    } while (0)

static inline int ftk_test_finish(const char *name)
{
    if (ftk_test_failures) {
        fprintf(stderr, "%s: %d check(s) failed\n", name, ftk_test_failures);
        return 1;
    }
    printf("%s: all checks passed\n", name);
    return 0;
}

/* A configuration without limits (PD, double root a = 1.2, forward) of a robot with a 0.05 m wheel
 * radius and a 0.26 m track (the paper's geometry). */
static inline ftk_config ftk_test_config(void)
{
    ftk_config cfg;
    (void)ftk_config_default(&cfg, 1.44, 2.4);
    cfg.wheel_radius = 0.05;
    cfg.track_width = 0.26;
    return cfg;
}

/* ftk_test_config with limits that bind on a 1 m circle at 0.5 m/s from an initial error: v_max 1 m/s,
 * omega_max 3 rad/s, a_max 1.5 m/s^2, wheel_speed_max 25 rad/s. */
static inline ftk_config ftk_test_limited_config(void)
{
    ftk_config cfg = ftk_test_config();
    cfg.limits.v_max = 1.0;
    cfg.limits.omega_max = 3.0;
    cfg.limits.a_max = 1.5;
    cfg.limits.wheel_speed_max = 25.0;
    return cfg;
}

/* ------------------------------------------------------------------ vector files */

typedef struct ftk_vec_file {
    FILE *fh;
    char path[1024];
    char token[256];
} ftk_vec_file;

/* Format version of the vector files (scripts/gen_vectors.py VERSION). */
#define FTK_VEC_VERSION 2

/* Open DIR/NAME and check its header "flatrack-vectors FTK_VEC_VERSION KIND". Exits on failure. */
static inline void ftk_vec_open(ftk_vec_file *vf, const char *dir, const char *name, const char *kind)
{
    char magic[64], got_kind[64];
    int version = 0;
    snprintf(vf->path, sizeof vf->path, "%s/%s", dir, name);
    vf->fh = fopen(vf->path, "r");
    if (vf->fh == NULL) {
        fprintf(stderr, "cannot open vector file %s\n", vf->path);
        exit(2);
    }
    if (fscanf(vf->fh, "%63s %d %63s", magic, &version, got_kind) != 3 || strcmp(magic, "flatrack-vectors") != 0 ||
        version != FTK_VEC_VERSION || strcmp(got_kind, kind) != 0) {
        fprintf(stderr, "%s: not a version %d '%s' vector file\n", vf->path, FTK_VEC_VERSION, kind);
        exit(2);
    }
}

/* Next token, skipping '#' comments to the end of their line; "" at end of file. */
static inline const char *ftk_vec_token(ftk_vec_file *vf)
{
    for (;;) {
        if (fscanf(vf->fh, "%255s", vf->token) != 1) {
            vf->token[0] = '\0';
            return vf->token;
        }
        if (vf->token[0] != '#') {
            return vf->token;
        }
        {
            int ch;
            while ((ch = fgetc(vf->fh)) != EOF && ch != '\n') {
            }
        }
    }
}

static inline void ftk_vec_expect(ftk_vec_file *vf, const char *word)
{
    const char *tok = ftk_vec_token(vf);
    if (strcmp(tok, word) != 0) {
        fprintf(stderr, "%s: expected '%s', found '%s'\n", vf->path, word, tok);
        exit(2);
    }
}

/* The next case header "case NAME": copies NAME into name and returns 1, or returns 0 at "end". */
static inline int ftk_vec_next_case(ftk_vec_file *vf, char *name, size_t name_size)
{
    const char *tok = ftk_vec_token(vf);
    if (strcmp(tok, "end") == 0) {
        return 0;
    }
    if (strcmp(tok, "case") != 0) {
        fprintf(stderr, "%s: expected 'case', found '%s'\n", vf->path, tok);
        exit(2);
    }
    snprintf(name, name_size, "%s", ftk_vec_token(vf));
    return 1;
}

static inline double ftk_vec_number(ftk_vec_file *vf)
{
    char *end = NULL;
    const char *tok = ftk_vec_token(vf);
    double value = strtod(tok, &end);
    if (tok[0] == '\0' || end == NULL || *end != '\0') {
        fprintf(stderr, "%s: expected a number, found '%s'\n", vf->path, tok);
        exit(2);
    }
    return value;
}

static inline void ftk_vec_numbers(ftk_vec_file *vf, double *out, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        out[i] = ftk_vec_number(vf);
    }
}

/* Config fields in the order of scripts/gen_vectors.py CONFIG_FIELDS. */
static inline ftk_config ftk_vec_config(ftk_vec_file *vf)
{
    double v[12];
    ftk_config cfg;
    ftk_vec_expect(vf, "config");
    ftk_vec_numbers(vf, v, 12);
    (void)ftk_config_default(&cfg, 0, 0); /* the fields the vectors do not carry (at_end) keep their defaults */
    cfg.kp = (ftk_real)v[0];
    cfg.kd = (ftk_real)v[1];
    cfg.ki = (ftk_real)v[2];
    cfg.direction = v[3] == 0 ? FTK_FORWARD : FTK_BIDIRECTIONAL;
    cfg.eps = (ftk_real)v[4];
    cfg.limits.v_max = (ftk_real)v[5];
    cfg.limits.omega_max = (ftk_real)v[6];
    cfg.limits.a_max = (ftk_real)v[7];
    cfg.limits.wheel_speed_max = (ftk_real)v[8];
    cfg.limits.integral_max = (ftk_real)v[9];
    cfg.wheel_radius = (ftk_real)v[10];
    cfg.track_width = (ftk_real)v[11];
    return cfg;
}

/* Parameter storage of one trajectory read from a vector file. */
typedef struct ftk_vec_traj {
    ftk_trajectory traj;
    double params[4096];
    ftk_real arrays[4096];
} ftk_vec_traj;

/* "params N p..." for a kind code; see tests/vectors/README.md for the layouts. */
static inline void ftk_vec_trajectory(ftk_vec_file *vf, int kind, ftk_vec_traj *out)
{
    size_t n, i;
    double *p = out->params;
    ftk_vec_expect(vf, "params");
    n = (size_t)ftk_vec_number(vf);
    if (n > 4096) {
        fprintf(stderr, "%s: too many parameters (%zu)\n", vf->path, n);
        exit(2);
    }
    ftk_vec_numbers(vf, p, n);
    memset(&out->traj, 0, sizeof out->traj);
    out->traj.kind = (ftk_trajectory_kind)kind;
    switch (kind) {
    case FTK_TRAJ_SINUSOID:
        out->traj.params.sinusoid.speed = p[0];
        out->traj.params.sinusoid.amplitude = p[1];
        out->traj.params.sinusoid.omega = p[2];
        out->traj.params.sinusoid.phase = p[3];
        out->traj.params.sinusoid.x0 = p[4];
        out->traj.params.sinusoid.y0 = p[5];
        break;
    case FTK_TRAJ_FIGURE_EIGHT:
        out->traj.params.figure_eight.x_amplitude = p[0];
        out->traj.params.figure_eight.y_amplitude = p[1];
        out->traj.params.figure_eight.period = p[2];
        out->traj.params.figure_eight.cx = p[3];
        out->traj.params.figure_eight.cy = p[4];
        break;
    case FTK_TRAJ_SUPERELLIPSE:
        out->traj.params.superellipse.radius = p[0];
        out->traj.params.superellipse.period = p[1];
        out->traj.params.superellipse.exponent = p[2];
        out->traj.params.superellipse.cx = p[3];
        out->traj.params.superellipse.cy = p[4];
        break;
    case FTK_TRAJ_CIRCLE:
        out->traj.params.circle.cx = p[0];
        out->traj.params.circle.cy = p[1];
        out->traj.params.circle.radius = p[2];
        out->traj.params.circle.speed = p[3];
        out->traj.params.circle.phase = p[4];
        break;
    case FTK_TRAJ_POLYNOMIAL: {
        const size_t nx = (size_t)p[0];
        const size_t ny = (size_t)p[1 + nx];
        for (i = 0; i < n; ++i) {
            out->arrays[i] = (ftk_real)p[i];
        }
        out->traj.params.polynomial.x = out->arrays + 1;
        out->traj.params.polynomial.nx = nx;
        out->traj.params.polynomial.y = out->arrays + 2 + nx;
        out->traj.params.polynomial.ny = ny;
        break;
    }
    case FTK_TRAJ_PIECEWISE: {
        const size_t k = (size_t)p[0];
        for (i = 0; i < n; ++i) {
            out->arrays[i] = (ftk_real)p[i];
        }
        out->traj.params.piecewise.n_segments = k;
        out->traj.params.piecewise.breaks = out->arrays + 1;
        out->traj.params.piecewise.coeffs = out->arrays + 2 + k;
        break;
    }
    default:
        fprintf(stderr, "%s: unknown trajectory kind %d\n", vf->path, kind);
        exit(2);
    }
}

/* Tracks the largest difference of a case; prints one line naming case, index and column. */
typedef struct ftk_vec_diff {
    double worst;       /* largest |got - expected| - allowed, > 0 is a failure */
    double worst_abs;   /* |got - expected| there */
    size_t index;
    int column;
    int failed;
} ftk_vec_diff;

static inline void ftk_vec_compare(ftk_vec_diff *d, size_t index, int column, double got, double expected, double tol_abs,
                            double tol_rel)
{
    const double diff = fabs(got - expected);
    const double excess = diff - (tol_abs + tol_rel * fabs(expected));
    if (!(got == expected) && !(excess <= 0)) {
        /* NaN or beyond tolerance */
        if (!d->failed || excess > d->worst || isnan(excess)) {
            d->worst = isnan(excess) ? INFINITY : excess;
            d->worst_abs = diff;
            d->index = index;
            d->column = column;
        }
        d->failed = 1;
    }
}

static inline void ftk_vec_report(const ftk_vec_diff *d, const char *file, const char *case_name, const char *const *columns,
                           double tol_abs, double tol_rel)
{
    if (d->failed) {
        fprintf(stderr,
                "%s: case %s: largest difference %.3g at index %zu, column %s (tolerance %.3g + %.3g |expected|)\n",
                file, case_name, d->worst_abs, d->index, columns[d->column], tol_abs, tol_rel);
        ++ftk_test_failures;
    }
}

#endif /* FTK_TEST_H */
