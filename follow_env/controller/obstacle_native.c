/* Compiled kernels of follow_env.controller.obstacle (module 1002): the obstacle reading of
 * a batch of N robots in one call. The numpy functions of obstacle.py are the reference; each
 * routine below names the one it mirrors and runs its formulas in the same operation order,
 * so the results are the same bits:
 *
 *   lidar_points   ranges -> robot-frame points (_valid_ranges, lidar_points)
 *   detect         the person gate (exclude_person), the outline distances (_distance), the
 *                  nearest point (_nearest) and its reading (_readings, _outward_normal)
 *   sector_minima  the smallest outline distance per bearing sector (sector_minima)
 *
 * The trigonometry of the beam directions stays numpy (obstacle.py passes cos and sin of the
 * angles); the square roots and angles here are the C library's hypot and atan2, the
 * functions numpy's float64 hypot and arctan2 call (on a CPU where numpy has an arctan2 of
 * its own, AVX-512, follow_env.native.libm_differs says so at import and obstacle.py uses
 * numpy). Strict IEEE double arithmetic: no
 * fast-math, no contraction into fused multiply-adds (the pragmas below, and
 * -ffp-contract=off from setup.py for gcc). numpy's maximum and minimum are mirrored with
 * their NaN propagation and their choice on equal values (the second argument, which decides
 * the sign of a zero).
 *
 * Points are C-contiguous float64 buffers (..., m, 2), one robot per leading index (the
 * batch shape, () for a single robot), in the robot frame [m]; a nan row is no return.
 * Outlines are (shape, a, b): shape 0 a circle of radius a (b unused), shape 1 a rectangle
 * of half extents a (X) and b (Y). A kernel raises TypeError for a buffer of another dtype,
 * not C-contiguous or (for outputs) read-only, ValueError for a wrong shape, and releases
 * every buffer it took.
 *
 * Plain CPython C API (METH_FASTCALL) and the buffer protocol: no numpy headers.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>

#include "../native_buffers.h"
#include "../native_numpy.h"

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(_MSC_VER)
#pragma fp_contract(off)
#endif

#define OBSTACLE_ABI 1 /* bump together with obstacle._OBSTACLE_ABI when a call changes */

#define PI Py_MATH_PI /* math.pi */
#define MAX_DIMS 32

/* ------------------------------------------------------------------------- buffers */

typedef struct {
    Py_buffer view;
    int held;
    void *data;
} Buf;

static void buf_release(Buf *b) { view_release(&b->view, &b->held); }

/* A C-contiguous, aligned buffer of 8-byte items of the format 'd' (float64) or 'l'/'q'
 * (int64), writable if asked; TypeError naming it otherwise. */
static int buf_get(PyObject *obj, Buf *b, int writable, int int64, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    const char *kind = int64 ? "int64" : "float64";
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) {
        if (!conversion_error()) {
            return -1; /* MemoryError, KeyboardInterrupt, ...: keep it */
        }
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous%s %s array, got %.100s", name,
                     writable ? " writable" : "", kind, Py_TYPE(obj)->tp_name);
        return -1;
    }
    b->held = 1;
    char f = format_char(b->view.format);
    int ok = int64 ? (f == 'l' || f == 'q') : f == 'd';
    if (b->view.itemsize != 8 || !ok || ((uintptr_t)b->view.buf & 7u) != 0 ||
        b->view.ndim > MAX_DIMS) {
        buf_release(b);
        PyErr_Format(PyExc_TypeError, "%s: expected an aligned %s array", name, kind);
        return -1;
    }
    b->data = b->view.buf;
    return 0;
}

/* ``obj`` as a float64 buffer, or nothing held (data NULL) when it is None. */
static int buf_get_optional(PyObject *obj, Buf *b, int writable, int int64, const char *name)
{
    if (obj == Py_None) {
        b->held = 0;
        b->data = NULL;
        return 0;
    }
    return buf_get(obj, b, writable, int64, name);
}

/* Is the shape of ``b`` the first ``nb`` dimensions of ``like`` followed by ``ntail`` more
 * (tail[0], tail[1])? ValueError "name: expected <expected>" otherwise. */
static int check_shape(const Buf *b, const Py_buffer *like, int nb, int ntail,
                       const Py_ssize_t *tail, const char *name, const char *expected)
{
    int ok = b->view.ndim == nb + ntail;
    for (int k = 0; ok && k < nb; k++) {
        ok = b->view.shape[k] == like->shape[k];
    }
    for (int k = 0; ok && k < ntail; k++) {
        ok = b->view.shape[nb + k] == tail[k];
    }
    if (!ok) {
        PyErr_Format(PyExc_ValueError, "%s: expected %s", name, expected);
        return -1;
    }
    return 0;
}

/* The points argument: shape (..., m, 2); sets the number of robots (the product of the
 * batch dimensions) and m. */
static int points_shape(const Buf *b, Py_ssize_t *n, Py_ssize_t *m)
{
    const Py_buffer *v = &b->view;
    if (v->ndim < 2 || v->shape[v->ndim - 1] != 2) {
        PyErr_SetString(PyExc_ValueError, "points: expected an (..., m, 2) array");
        return -1;
    }
    *n = 1;
    for (int k = 0; k < v->ndim - 2; k++) {
        *n *= v->shape[k];
    }
    *m = v->shape[v->ndim - 2];
    return 0;
}

/* ------------------------------------------------------------------------ outlines */

typedef struct {
    int rectangle; /* 0: circle of radius a; 1: rectangle of half extents a (X), b (Y) */
    double a, b;
} Outline;

static int outline_get(PyObject *const *args, Outline *o)
{
    long shape = PyLong_AsLong(args[0]);
    if (shape == -1 && PyErr_Occurred()) {
        return -1;
    }
    if (shape != 0 && shape != 1) {
        PyErr_SetString(PyExc_ValueError, "shape: expected 0 (circle) or 1 (rectangle)");
        return -1;
    }
    o->rectangle = (int)shape;
    o->a = PyFloat_AsDouble(args[1]);
    if (o->a == -1.0 && PyErr_Occurred()) {
        return -1;
    }
    o->b = PyFloat_AsDouble(args[2]);
    if (o->b == -1.0 && PyErr_Occurred()) {
        return -1;
    }
    return 0;
}

/* _distance: the outline distance of the point (x, y) [m], 0 on or inside, nan for a nan
 * point. Circle max(hypot(x, y) - R, 0); rectangle
 * hypot(max(|x| - hx, 0), max(|y| - hy, 0)). */
static inline double outline_distance(const Outline *o, double x, double y)
{
    if (!o->rectangle) {
        return np_maximum(hypot(x, y) - o->a, 0.0);
    }
    return hypot(np_maximum(fabs(x) - o->a, 0.0), np_maximum(fabs(y) - o->b, 0.0));
}

/* _outward_normal: the outward unit normal (nx, ny) of the outline at the boundary point
 * nearest the finite point (x, y) at outline distance d. */
static void outward_normal(const Outline *o, double x, double y, double d, double *nx,
                           double *ny)
{
    if (!o->rectangle) {
        double norm = hypot(x, y);
        int centre = norm == 0.0;
        double safe = centre ? 1.0 : norm;
        *nx = centre ? 1.0 : x / safe;
        *ny = centre ? 0.0 : y / safe;
        return;
    }
    double sx = x >= 0.0 ? 1.0 : -1.0, sy = y >= 0.0 ? 1.0 : -1.0;
    double ex = fabs(x) - o->a, ey = fabs(y) - o->b;
    int outside = (ex > 0.0) | (ey > 0.0);
    double safe = outside ? d : 1.0;
    int face_x = -ex <= -ey; /* inside or on: the slack to the X faces is the smaller */
    *nx = outside ? sx * np_maximum(ex, 0.0) / safe : (face_x ? sx : 0.0);
    *ny = outside ? sy * np_maximum(ey, 0.0) / safe : (face_x ? 0.0 : sy);
}

/* _readings: theta [rad] and r = (rx, ry) [m] of the obstacle point (x, y) at outline
 * distance d; nan when d is not finite (nothing seen). r is d times the inward normal,
 * theta = atan2(-ny, -nx) + 0.0 (no -0.0), -pi turned into +pi. */
static void reading(const Outline *o, double x, double y, double d, double *theta, double *rx,
                    double *ry)
{
    if (!isfinite(d)) {
        *theta = *rx = *ry = NAN;
        return;
    }
    double nx, ny;
    outward_normal(o, x, y, d, &nx, &ny);
    double t = atan2(-ny, -nx) + 0.0;
    *theta = t == -PI ? PI : t;
    *rx = 0.0 - d * nx;
    *ry = 0.0 - d * ny;
}

/* -------------------------------------------------------------------- lidar points */

PyDoc_STRVAR(lidar_points_doc,
"lidar_points(out, ranges, cos, sin, origin) -> None\n\n"
"obstacle.lidar_points: out (..., n, 2) gets origin + rho * (cos, sin) per beam, rho the\n"
"range where it is finite and > 0, else nan (no return). ranges (..., n) [m]; cos, sin (n,)\n"
"of the beam angles; origin (2,) [m]; all float64.");

static PyObject *py_lidar_points(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "lidar_points expects 5 arguments");
        return NULL;
    }
    Buf out = {0}, ranges = {0}, cos_b = {0}, sin_b = {0}, origin = {0};
    PyObject *result = NULL;
    if (buf_get(args[0], &out, 1, 0, "out") < 0 || buf_get(args[1], &ranges, 0, 0, "ranges") < 0 ||
        buf_get(args[2], &cos_b, 0, 0, "cos") < 0 || buf_get(args[3], &sin_b, 0, 0, "sin") < 0 ||
        buf_get(args[4], &origin, 0, 0, "origin") < 0) {
        goto done;
    }
    const Py_buffer *rv = &ranges.view;
    if (rv->ndim < 1) {
        PyErr_SetString(PyExc_ValueError, "ranges: expected an (..., n) array");
        goto done;
    }
    Py_ssize_t n = rv->shape[rv->ndim - 1], two = 2;
    if (check_shape(&cos_b, rv, 0, 1, &n, "cos", "(n,), n the last dimension of ranges") < 0 ||
        check_shape(&sin_b, rv, 0, 1, &n, "sin", "(n,), n the last dimension of ranges") < 0 ||
        check_shape(&origin, rv, 0, 1, &two, "origin", "(2,)") < 0 ||
        check_shape(&out, rv, rv->ndim, 1, &two, "out", "the shape of ranges + (2,)") < 0) {
        goto done;
    }
    const double *rho = ranges.data, *c = cos_b.data, *s = sin_b.data, *org = origin.data;
    double *p = out.data, ox = org[0], oy = org[1];
    Py_ssize_t rows = n > 0 ? rv->len / 8 / n : 0; /* scans: the product of ranges' batch */
    for (Py_ssize_t i = 0; i < rows; i++, rho += n, p += 2 * n) {
        for (Py_ssize_t j = 0; j < n; j++) {
            double r = rho[j];
            r = (isfinite(r) && r > 0.0) ? r : NAN; /* _valid_ranges */
            p[2 * j] = r * c[j] + ox;               /* rho[..., None] * unit + origin */
            p[2 * j + 1] = r * s[j] + oy;
        }
    }
    result = Py_NewRef(Py_None);
done:
    buf_release(&out);
    buf_release(&ranges);
    buf_release(&cos_b);
    buf_release(&sin_b);
    buf_release(&origin);
    return result;
}

/* -------------------------------------------------------------------------- detect */

PyDoc_STRVAR(detect_doc,
"detect(points_out, d_out, d, theta, r, point, index, points, person, gate, shape, a, b)\n"
"    -> None\n\n"
"What obstacle.detect_points computes from the pooled points (..., m, 2) [m] of N robots:\n"
"the points within ``gate`` of the person gated to nan (exclude_person; person (..., 2) or\n"
"None, a nan row = no person; gate a number or (...,), <= 0 disables), their outline\n"
"distances (_distance) and the reading of the nearest one (_nearest: the first minimum,\n"
"nan never wins). Outputs (float64 unless said): points_out (..., m, 2) the gated points\n"
"(may be points itself; None: not written), d_out (..., m), d (...) the nearest distance\n"
"(inf: nothing seen), theta (...) [rad], r (..., 2) [m], point (..., 2) [m] (nan when\n"
"nothing is seen), index (...) int64 the nearest point's row (-1 when m = 0; None: not\n"
"written). Outline: shape 0 a circle of radius a, 1 a rectangle of half extents a, b.");

static PyObject *py_detect(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 13) {
        PyErr_SetString(PyExc_TypeError, "detect expects 13 arguments");
        return NULL;
    }
    Buf points_out = {0}, d_out = {0}, d_b = {0}, theta_b = {0}, r_b = {0}, point_b = {0},
        index_b = {0}, points = {0}, person = {0}, gates = {0};
    PyObject *result = NULL;
    Outline o;
    double gate = 0.0;
    Py_ssize_t n, m, two = 2;
    if (buf_get_optional(args[0], &points_out, 1, 0, "points_out") < 0 ||
        buf_get(args[1], &d_out, 1, 0, "d_out") < 0 || buf_get(args[2], &d_b, 1, 0, "d") < 0 ||
        buf_get(args[3], &theta_b, 1, 0, "theta") < 0 || buf_get(args[4], &r_b, 1, 0, "r") < 0 ||
        buf_get(args[5], &point_b, 1, 0, "point") < 0 ||
        buf_get_optional(args[6], &index_b, 1, 1, "index") < 0 ||
        buf_get(args[7], &points, 0, 0, "points") < 0 ||
        buf_get_optional(args[8], &person, 0, 0, "person") < 0) {
        goto done;
    }
    /* gate: a number, a 0-d array, or one per robot */
    if (PyObject_CheckBuffer(args[9])) {
        if (buf_get(args[9], &gates, 0, 0, "gate") < 0) {
            goto done;
        }
        if (gates.view.ndim == 0) {
            gate = *(const double *)gates.data;
            buf_release(&gates);
            gates.data = NULL;
        }
    }
    else {
        gate = PyFloat_AsDouble(args[9]);
        if (gate == -1.0 && PyErr_Occurred()) {
            goto done;
        }
    }
    if (outline_get(args + 10, &o) < 0 || points_shape(&points, &n, &m) < 0) {
        goto done;
    }
    const Py_buffer *pv = &points.view;
    int nb = pv->ndim - 2;
    if ((points_out.held &&
         check_shape(&points_out, pv, pv->ndim, 0, NULL, "points_out", "the shape of points") <
             0) ||
        check_shape(&d_out, pv, nb + 1, 0, NULL, "d_out", "(..., m) for points (..., m, 2)") < 0 ||
        check_shape(&d_b, pv, nb, 0, NULL, "d", "(...) for points (..., m, 2)") < 0 ||
        check_shape(&theta_b, pv, nb, 0, NULL, "theta", "(...) for points (..., m, 2)") < 0 ||
        check_shape(&r_b, pv, nb, 1, &two, "r", "(..., 2) for points (..., m, 2)") < 0 ||
        check_shape(&point_b, pv, nb, 1, &two, "point", "(..., 2) for points (..., m, 2)") < 0 ||
        (index_b.held &&
         check_shape(&index_b, pv, nb, 0, NULL, "index", "(...) for points (..., m, 2)") < 0) ||
        (person.held &&
         check_shape(&person, pv, nb, 1, &two, "person", "(..., 2) for points (..., m, 2)") <
             0) ||
        (gates.held &&
         check_shape(&gates, pv, nb, 0, NULL, "gate", "a number or (...) for points (..., m, 2)") <
             0)) {
        goto done;
    }
    const double *pts = points.data, *per = person.data, *gat = gates.data;
    double *pout = points_out.data, *dout = d_out.data;
    double *dn = d_b.data, *th = theta_b.data, *rr = r_b.data, *pp = point_b.data;
    int64_t *idx = index_b.data;
    for (Py_ssize_t i = 0; i < n; i++) {
        /* exclude_person: gated where (dx^2 + dy^2 <= gate^2) & (gate > 0); a nan person
         * row compares False */
        double g = gat != NULL ? gat[i] : gate;
        int gating = per != NULL && g > 0.0;
        double g2 = g * g, qx = gating ? per[2 * i] : 0.0, qy = gating ? per[2 * i + 1] : 0.0;
        const double *p = pts + 2 * m * i;
        double *po = pout != NULL ? pout + 2 * m * i : NULL, *d = dout + m * i;
        double best = INFINITY; /* _nearest: key = np.fmin(d, inf), argmin, key.min() */
        Py_ssize_t best_j = m > 0 ? 0 : -1;
        for (Py_ssize_t j = 0; j < m; j++) {
            double x = p[2 * j], y = p[2 * j + 1];
            if (gating) {
                double dx = x - qx, dy = y - qy;
                if (dx * dx + dy * dy <= g2) {
                    x = y = NAN;
                }
            }
            if (po != NULL) {
                po[2 * j] = x;
                po[2 * j + 1] = y;
            }
            double dj = outline_distance(&o, x, y);
            d[j] = dj;
            double key = dj != dj ? INFINITY : dj;
            if (key < best) { /* the first minimum: a later equal one does not win */
                best = key;
                best_j = j;
            }
        }
        /* the nearest point: nan when nothing is seen (best is inf) */
        double x = NAN, y = NAN;
        if (best < INFINITY) {
            x = p[2 * best_j];
            y = p[2 * best_j + 1]; /* not gated: a gated point has a nan distance */
        }
        dn[i] = best;
        pp[2 * i] = x;
        pp[2 * i + 1] = y;
        reading(&o, x, y, best, th + i, rr + 2 * i, rr + 2 * i + 1);
        if (idx != NULL) {
            idx[i] = (int64_t)best_j;
        }
    }
    result = Py_NewRef(Py_None);
done:
    buf_release(&points_out);
    buf_release(&d_out);
    buf_release(&d_b);
    buf_release(&theta_b);
    buf_release(&r_b);
    buf_release(&point_b);
    buf_release(&index_b);
    buf_release(&points);
    buf_release(&person);
    buf_release(&gates);
    return result;
}

/* ------------------------------------------------------------------- sector minima */

/* The sector of a point is floor((atan2(y, x) + pi) * factor) modulo n_sectors, and atan2 is
 * most of its cost. So each bearing is first placed with a cheap arctangent: Abramowitz &
 * Stegun 4.4.47, atan t = t (a1 + a3 t^2 + ... + a9 t^8) on [0, 1], error below 1.2e-5 rad
 * (1.15e-5 on a grid of 2e7 points), carried to the four quadrants as atan2 does (the sign
 * of y gives the sign, -0.0 too). Where that bearing lies farther than BEARING_MARGIN (80
 * times the error) from every sector boundary, its floor is the floor of numpy's own value
 * (whose rounding errors are below 1e-15 rad); elsewhere (near a boundary, at the centre, a
 * coordinate at infinity) atan2 decides, in sector_minima's own formula. The cheap bearings
 * of a block of points are computed first, without branches, then the block is placed. */
#define ATAN_A1 0.9998660
#define ATAN_A3 -0.3302995
#define ATAN_A5 0.1801410
#define ATAN_A7 -0.0851330
#define ATAN_A9 0.0208351
#define BEARING_MARGIN 1e-3 /* [rad] */
#define BLOCK 64            /* points per block */

/* (a + pi) * factor for the cheap bearing a of each of the ``count`` points ``p``; nan where
 * it is not defined (the centre, both coordinates infinite, a nan point). */
static void cheap_sectors(const double *p, Py_ssize_t count, double factor, double *v)
{
    for (Py_ssize_t j = 0; j < count; j++) {
        double x = p[2 * j], y = p[2 * j + 1];
        double ax = fabs(x), ay = fabs(y);
        double big = ax > ay ? ax : ay, small = ax > ay ? ay : ax;
        double t = small / big, t2 = t * t;
        double a = t * (ATAN_A1 + t2 * (ATAN_A3 + t2 * (ATAN_A5 + t2 * (ATAN_A7 + t2 * ATAN_A9))));
        a = ay > ax ? 0.5 * PI - a : a; /* above the diagonal */
        a = x < 0.0 ? PI - a : a;       /* left half */
        a = copysign(a, y);             /* a >= 0 here */
        v[j] = (a + PI) * factor;
    }
}

/* The sector of the point (x, y), floor((atan2(y, x) + pi) * factor) as np.intp modulo
 * n_sectors, given its cheap value v (cheap_sectors); -1 when its bearing is nan. */
static inline Py_ssize_t sector_of(double x, double y, double v, double factor, double margin,
                                   Py_ssize_t n_sectors)
{
    double lo = v - margin, hi = v + margin;
    Py_ssize_t k = lo >= 0.0 ? (Py_ssize_t)lo : -1; /* floor: lo is not negative */
    if (k < 0 || k != (Py_ssize_t)hi) {
        double exact = floor((atan2(y, x) + PI) * factor);
        if (!(exact >= 0.0 && exact <= (double)n_sectors)) {
            return -1; /* a bearing in [-pi, pi] is always in range */
        }
        k = (Py_ssize_t)exact;
    }
    return k == n_sectors ? 0 : k; /* k in [0, n_sectors]: the modulo */
}

PyDoc_STRVAR(sector_minima_doc,
"sector_minima(out, points, points_d, shape, a, b, range_max) -> bool\n\n"
"obstacle.sector_minima: out (..., n_sectors) gets per robot the smallest finite outline\n"
"distance of its points (..., m, 2) [m] in each bearing sector, floor((atan2(y, x) + pi) *\n"
"(n_sectors / 2 pi)) modulo n_sectors, capped at (and range_max where empty) range_max [m].\n"
"points_d (..., m) [m]: the points' outline distances, or None to compute them (_distance).\n"
"Returns False, out undefined, when a point of finite distance has no bearing (a nan point\n"
"with a finite points_d: numpy's cast of nan to an index is the caller's to make).");

static PyObject *py_sector_minima(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "sector_minima expects 7 arguments");
        return NULL;
    }
    Buf out = {0}, points = {0}, dist = {0};
    PyObject *result = NULL;
    Outline o;
    Py_ssize_t n, m;
    double range_max;
    if (buf_get(args[0], &out, 1, 0, "out") < 0 || buf_get(args[1], &points, 0, 0, "points") < 0 ||
        buf_get_optional(args[2], &dist, 0, 0, "points_d") < 0 || outline_get(args + 3, &o) < 0) {
        goto done;
    }
    range_max = PyFloat_AsDouble(args[6]);
    if ((range_max == -1.0 && PyErr_Occurred()) || points_shape(&points, &n, &m) < 0) {
        goto done;
    }
    const Py_buffer *pv = &points.view;
    int nb = pv->ndim - 2;
    if (out.view.ndim != nb + 1 || out.view.shape[nb] < 1) {
        PyErr_SetString(PyExc_ValueError,
                        "out: expected (..., n_sectors), n_sectors >= 1, for points (..., m, 2)");
        goto done;
    }
    Py_ssize_t k_n = out.view.shape[nb];
    if (check_shape(&out, pv, nb, 1, &k_n, "out", "(..., n_sectors) for points (..., m, 2)") <
            0 ||
        (dist.held &&
         check_shape(&dist, pv, nb + 1, 0, NULL, "points_d", "(..., m) for points (..., m, 2)") <
             0)) {
        goto done;
    }
    const double *pts = points.data, *pd = dist.data;
    double *mins = out.data;
    const double factor = (double)k_n / (2.0 * PI); /* n_sectors / _TWO_PI */
    const double margin = BEARING_MARGIN * (factor + 1.0);
    double v[BLOCK];
    int ok = 1;
    for (Py_ssize_t i = 0; ok && i < n; i++) {
        double *row = mins + k_n * i;
        for (Py_ssize_t k = 0; k < k_n; k++) {
            row[k] = range_max; /* np.full(..., float(range_max)) */
        }
        for (Py_ssize_t start = 0; ok && start < m; start += BLOCK) {
            const double *p = pts + 2 * (m * i + start);
            const double *d_in = pd != NULL ? pd + m * i + start : NULL;
            Py_ssize_t count = m - start < BLOCK ? m - start : BLOCK;
            cheap_sectors(p, count, factor, v);
            for (Py_ssize_t j = 0; j < count; j++) {
                double x = p[2 * j], y = p[2 * j + 1];
                double d = d_in != NULL ? d_in[j] : outline_distance(&o, x, y);
                if (!isfinite(d)) {
                    continue; /* invalid: np.minimum.at with inf changes nothing */
                }
                Py_ssize_t k = sector_of(x, y, v[j], factor, margin, k_n);
                if (k < 0) {
                    ok = 0;
                    break;
                }
                row[k] = np_minimum(row[k], d);
            }
        }
    }
    result = Py_NewRef(ok ? Py_True : Py_False);
done:
    buf_release(&out);
    buf_release(&points);
    buf_release(&dist);
    return result;
}

/* ----------------------------------------------------------------------- module */

static PyMethodDef methods[] = {
    {"lidar_points", (PyCFunction)(void (*)(void))py_lidar_points, METH_FASTCALL,
     lidar_points_doc},
    {"detect", (PyCFunction)(void (*)(void))py_detect, METH_FASTCALL, detect_doc},
    {"sector_minima", (PyCFunction)(void (*)(void))py_sector_minima, METH_FASTCALL,
     sector_minima_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    "follow_env.controller.obstacle_native",
    "Compiled kernels of follow_env.controller.obstacle (see that module; numpy is the "
    "reference).",
    -1,
    methods,
    NULL,
    NULL,
    NULL,
    NULL,
};

PyMODINIT_FUNC PyInit_obstacle_native(void)
{
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL && PyModule_AddIntConstant(mod, "ABI", OBSTACLE_ABI) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
