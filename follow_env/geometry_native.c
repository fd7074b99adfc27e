/* Compiled kernels of follow_env.geometry: the same queries as its numpy reference functions
 * (_ray_cast_numpy, _segment_blocked_numpy, _distance_to_geometry_numpy and the two
 * _*_outline_clearance_numpy), as plain C loops over primitives.
 *
 * Plain CPython C API (METH_FASTCALL) and the buffer protocol: no numpy headers, so building
 * needs only a C compiler. Arrays are C-contiguous float64 buffers; a kernel raises TypeError
 * for anything else and follow_env.geometry converts and retries. Strict IEEE double
 * arithmetic: no fast-math, no contraction into fused multiply-adds (the pragmas below, and
 * -ffp-contract=off from setup.py for gcc), and the formulas are the numpy reference's, in
 * its operation order, so results agree to rounding (see cast_ray for the one deliberate
 * difference at polygon vertices).
 *
 * The static obstacles come as the bytes StaticGeometry.packed (built once per geometry by
 * follow_env.geometry._pack_static), a float64 array laid out as
 *
 *     [nc, ns, npoly,
 *      circles   nc x (cx, cy, r),
 *      edges     ns x (x0, y0, x1, y1, ex, ey, e_len2, p0_cross_e),
 *      polygons  npoly x (end, cx, cy, radius)]
 *
 * with counts stored as doubles; a polygon's edges run up to ``end`` (exclusive) and it lies
 * in the circle (cx, cy, radius) (its vertices' centroid and farthest vertex), which lets
 * ray_cast skip the edges of polygons a ray cannot reach. Dynamic circles are a separate
 * (m, 3) buffer or None, taken after the static circles (the order of numpy's argmin).
 *
 * The *_batch kernels (end of the file) answer for N worlds in one call: the N packed layouts
 * concatenated with (N + 1,) offsets (follow_env.geometry.GeometryBatch) and the N worlds'
 * dynamic circles concatenated with (N + 1,) row offsets (CircleBatch); each world runs the
 * single-world routines, so row i is the single-world answer bit for bit.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "native_buffers.h"
#include "native_numpy.h"

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(_MSC_VER)
#pragma fp_contract(off)
#endif

#define PACK_LAYOUT 2 /* bump together with geometry._PACK_LAYOUT when the layout changes */
#define EDGE_STRIDE 8
#define POLY_STRIDE 4
#define POLY_END(sc, p) ((Py_ssize_t)(sc)->poly[POLY_STRIDE * (p)])

/* ------------------------------------------------------------------------- inputs */

typedef struct {
    const double *circ; /* static circles, nc x 3 */
    Py_ssize_t nc;
    const double *dyn; /* dynamic circles, nd x 3 (may be NULL) */
    Py_ssize_t nd;
    const double *edge; /* ns x EDGE_STRIDE */
    Py_ssize_t ns;
    const double *poly; /* npoly x POLY_STRIDE */
    Py_ssize_t npoly;
} Scene;

typedef struct {
    Py_buffer view;
    int held;
    double *data;
    Py_ssize_t n; /* number of doubles */
} F64;

static void f64_release(F64 *b) { view_release(&b->view, &b->held); }

static int is_f64_format(const char *fmt) { return format_char(fmt) == 'd'; }

/* A C-contiguous, aligned float64 buffer; TypeError otherwise (the caller converts). */
static int f64_get(PyObject *obj, F64 *b, int writable, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) {
        if (!conversion_error()) {
            return -1; /* MemoryError, KeyboardInterrupt, ...: keep it */
        }
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous%s float64 buffer, got %.100s",
                     name, writable ? " writable" : "", Py_TYPE(obj)->tp_name);
        return -1;
    }
    b->held = 1;
    if (b->view.itemsize != 8 || !is_f64_format(b->view.format) ||
        ((uintptr_t)b->view.buf & 7u) != 0) {
        f64_release(b);
        PyErr_Format(PyExc_TypeError, "%s: expected an aligned float64 buffer", name);
        return -1;
    }
    b->data = (double *)b->view.buf;
    b->n = b->view.len / 8;
    return 0;
}

/* The first k (<= 3) coordinates of a point: a float64 buffer or any sequence of numbers. */
static int get_coords(PyObject *obj, int k, double *xyz, const char *name)
{
    Py_buffer view;
    if (PyObject_CheckBuffer(obj) &&
        PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) == 0) {
        int ok = view.itemsize == 8 && is_f64_format(view.format) && view.len >= 8 * k;
        if (ok) {
            memcpy(xyz, view.buf, (size_t)k * sizeof(double));
        }
        PyBuffer_Release(&view);
        if (ok) {
            return 0;
        }
    }
    else if (PyErr_Occurred()) {
        if (!conversion_error()) {
            return -1;
        }
        PyErr_Clear();
    }
    for (int i = 0; i < k; i++) {
        PyObject *item = PySequence_GetItem(obj, i);
        if (item == NULL) {
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError, "%s: expected at least %d numbers", name, k);
            return -1;
        }
        xyz[i] = PyFloat_AsDouble(item);
        Py_DECREF(item);
        if (xyz[i] == -1.0 && PyErr_Occurred()) {
            return -1;
        }
    }
    return 0;
}

static int get_double(PyObject *obj, double *x)
{
    *x = PyFloat_AsDouble(obj);
    return (*x == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

/* Fill sc (no dynamic circles) from one world's packed geometry: total doubles at h, the
 * layout above; ValueError when malformed. */
static int scene_parse(const double *h, Py_ssize_t total, Scene *sc)
{
    if (total < 3) {
        PyErr_SetString(PyExc_ValueError, "static: malformed packed geometry");
        return -1;
    }
    double nc = h[0], ns = h[1], npoly = h[2];
    if (!(nc >= 0 && ns >= 0 && npoly >= 0 && nc == floor(nc) && ns == floor(ns) &&
          npoly == floor(npoly) &&
          3.0 + 3.0 * nc + EDGE_STRIDE * ns + POLY_STRIDE * npoly == (double)total)) {
        PyErr_SetString(PyExc_ValueError, "static: malformed packed geometry");
        return -1;
    }
    sc->nc = (Py_ssize_t)nc;
    sc->ns = (Py_ssize_t)ns;
    sc->npoly = (Py_ssize_t)npoly;
    sc->circ = h + 3;
    sc->edge = sc->circ + 3 * sc->nc;
    sc->poly = sc->edge + EDGE_STRIDE * sc->ns;
    double prev = 0.0;
    for (Py_ssize_t p = 0; p < sc->npoly; p++) {
        double end = sc->poly[POLY_STRIDE * p];
        if (!(end > prev && end <= ns && end == floor(end))) {
            PyErr_SetString(PyExc_ValueError, "static: malformed packed geometry");
            return -1;
        }
        prev = end;
    }
    if (prev != ns) {
        PyErr_SetString(PyExc_ValueError, "static: malformed packed geometry");
        return -1;
    }
    sc->dyn = NULL;
    sc->nd = 0;
    return 0;
}

/* Fill scene from StaticGeometry.packed and the dynamic circles (None or an (m, 3) buffer). */
static int scene_get(PyObject *packed, PyObject *dynamic, Scene *sc, F64 *dyn_buf)
{
    dyn_buf->held = 0;
    if (!PyBytes_Check(packed)) {
        PyErr_SetString(PyExc_TypeError, "static: expected StaticGeometry.packed (bytes)");
        return -1;
    }
    Py_ssize_t len = PyBytes_GET_SIZE(packed);
    const double *h = (const double *)PyBytes_AS_STRING(packed);
    if (len % 8 != 0 || ((uintptr_t)h & 7u) != 0) {
        PyErr_SetString(PyExc_ValueError, "static: malformed packed geometry");
        return -1;
    }
    if (scene_parse(h, len / 8, sc) < 0) {
        return -1;
    }
    if (dynamic != Py_None) {
        if (f64_get(dynamic, dyn_buf, 0, "dynamic_circles") < 0) {
            return -1;
        }
        if (dyn_buf->n % 3 != 0) {
            f64_release(dyn_buf);
            PyErr_SetString(PyExc_ValueError, "dynamic_circles: expected an (m, 3) array");
            return -1;
        }
        sc->dyn = dyn_buf->data;
        sc->nd = dyn_buf->n / 3;
    }
    return 0;
}

/* Circle i of static then dynamic circles (the order of _all_circles). */
static inline const double *scene_circle(const Scene *sc, Py_ssize_t i)
{
    return i < sc->nc ? sc->circ + 3 * i : sc->dyn + 3 * (i - sc->nc);
}

/* ---------------------------------------------------------------------- helpers */

/* np.clip(x, lo, hi): NaN stays NaN. */
static inline double clip(double x, double lo, double hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

/* Python's builtin min(a, b) / max(a, b). */
static inline double py_min(double a, double b) { return b < a ? b : a; }
static inline double py_max(double a, double b) { return b > a ? b : a; }

/* One step of np.argmin: NaN counts as the smallest value, the first one wins. */
static inline int argmin_takes(Py_ssize_t k, double best, double v)
{
    return k < 0 || (best == best && (v != v || v < best));
}

/* Is (ox, oy) inside (or on) some polygon? cross(e, o - p0) = p0_cross_e - (ey ox - ex oy)
 * must be >= 0 for every edge of a counter-clockwise convex polygon (ray_cast's form). */
static int inside_polygons_ray(const Scene *sc, double ox, double oy)
{
    Py_ssize_t i = 0;
    for (Py_ssize_t p = 0; p < sc->npoly; p++) {
        Py_ssize_t end = POLY_END(sc, p);
        int inside = 1;
        for (; i < end; i++) {
            const double *E = sc->edge + EDGE_STRIDE * i;
            double wxe = E[7] - (E[5] * ox - E[4] * oy);
            if (!(wxe >= 0.0)) {
                inside = 0;
                i = end;
                break;
            }
        }
        if (inside) {
            return 1;
        }
    }
    return 0;
}

/* --------------------------------------------------------------------- ray cast */

/* Per-origin terms of every primitive, computed once for all rays from one origin, as
 * separate arrays: circles fx, fy, cc with f = c - o and cc = |f|^2 - r^2; edges ex, ey,
 * w x e, p0 - o, p1 - o with w = p0 - o and w x e = cross(e, o - p0) = p0_cross_e -
 * (ey ox - ex oy); polygons fx, fy (bounding-circle centre - o) and the bounding radius
 * widened by 1e-9 relative, far more than any rounding of the cull test in cast_ray. */
#define CIRCLE_PREP 3
#define EDGE_PREP 7
#define POLY_PREP 3

static inline Py_ssize_t prep_size(const Scene *sc)
{
    return CIRCLE_PREP * (sc->nc + sc->nd) + EDGE_PREP * sc->ns + POLY_PREP * sc->npoly;
}

/* Fill prep for origin (ox, oy); return 1 when the origin is inside (or on) an obstacle:
 * cc <= 0 for a circle, w x e >= 0 for every edge of a polygon. */
static int prep_origin(const Scene *sc, double ox, double oy, double *prep)
{
    int inside = 0;
    Py_ssize_t m = sc->nc + sc->nd, ns = sc->ns, np = sc->npoly;
    double *fx = prep, *fy = fx + m, *cc = fy + m;
    for (Py_ssize_t i = 0; i < m; i++) {
        const double *C = scene_circle(sc, i);
        fx[i] = C[0] - ox;
        fy[i] = C[1] - oy;
        cc[i] = (fx[i] * fx[i] + fy[i] * fy[i]) - C[2] * C[2];
        inside |= cc[i] <= 0.0;
    }
    double *ex = cc + m, *ey = ex + ns, *wxe = ey + ns;
    double *w0x = wxe + ns, *w0y = w0x + ns, *w1x = w0y + ns, *w1y = w1x + ns;
    double *pfx = w1y + ns, *pfy = pfx + np, *pr = pfy + np;
    Py_ssize_t i = 0;
    for (Py_ssize_t p = 0; p < np; p++) {
        const double *Q = sc->poly + POLY_STRIDE * p;
        pfx[p] = Q[1] - ox;
        pfy[p] = Q[2] - oy;
        pr[p] = Q[3] + 1e-9 * (Q[3] + fabs(pfx[p]) + fabs(pfy[p]));
        Py_ssize_t end = POLY_END(sc, p);
        int in_poly = 1;
        for (; i < end; i++) {
            const double *E = sc->edge + EDGE_STRIDE * i;
            ex[i] = E[4];
            ey[i] = E[5];
            wxe[i] = E[7] - (E[5] * ox - E[4] * oy);
            w0x[i] = E[0] - ox;
            w0y[i] = E[1] - oy;
            w1x[i] = E[2] - ox;
            w1y[i] = E[3] - oy;
            in_poly &= wxe[i] >= 0.0;
        }
        inside |= in_poly;
    }
    return inside;
}

/* Distance along the ray o + t (ux, uy) to the first primitive (origin outside every
 * obstacle), inf when nothing is hit within max_range. The numpy formulas: circles
 * t = b - sqrt(b^2 - cc) with b = u . f (a miss when b^2 - cc < 0, where numpy's sqrt gives
 * nan); edges t = (w x e) / (u x e), a hit needs t >= 0 and s in [0, 1]
 * (inclusive) for s = (w x u) / (u x e). Parallel edges (u x e = 0) give t = +-inf or nan,
 * which never lower the minimum, as in numpy. The s test is done without dividing, as
 * signs: s = ((p0 - o) x u) / D and 1 - s = -((p1 - o) x u) / D with D = u x e; the side
 * (p - o) x u of a vertex is then the same number for both edges that share it, so a ray
 * through a vertex always hits one of them (watertight; numpy's two rounded quotients can
 * both miss and let such a ray through, which is the only place the two differ beyond
 * rounding of the result). A polygon's edges are skipped when the ray passes outside its
 * (widened) bounding circle or the circle starts beyond the nearest hit so far or max_range:
 * no edge hit can be lost (short of a ray grazing an edge within rounding, which is
 * ambiguous in the reference too). */
static double cast_ray(const Scene *sc, const double *prep, double ux, double uy,
                       double max_range)
{
    double best = INFINITY;
    Py_ssize_t m = sc->nc + sc->nd, ns = sc->ns, np = sc->npoly;
    const double *fx = prep, *fy = fx + m, *cc = fy + m;
    for (Py_ssize_t i = 0; i < m; i++) {
        double b = fx[i] * ux + fy[i] * uy;
        double disc = b * b - cc[i];
        if (!(disc >= 0.0)) {
            continue; /* numpy's sqrt gives nan: a miss (most rays miss most circles) */
        }
        double t = b - sqrt(disc);
        best = (t >= 0.0 && t < best) ? t : best;
    }
    const double *ex = cc + m, *ey = ex + ns, *wxe = ey + ns;
    const double *w0x = wxe + ns, *w0y = w0x + ns, *w1x = w0y + ns, *w1y = w1x + ns;
    const double *pfx = w1y + ns, *pfy = pfx + np, *pr = pfy + np;
    Py_ssize_t start = 0;
    for (Py_ssize_t p = 0; p < np; p++) {
        Py_ssize_t end = POLY_END(sc, p);
        double along = pfx[p] * ux + pfy[p] * uy, across = pfx[p] * uy - pfy[p] * ux;
        double bound = best < max_range ? best : max_range;
        if (!(fabs(across) > pr[p] || along < -pr[p] || along - pr[p] > bound)) {
            for (Py_ssize_t i = start; i < end; i++) {
                double u_cross_e = ey[i] * ux - ex[i] * uy;
                double side0 = w0x[i] * uy - w0y[i] * ux, side1 = w1x[i] * uy - w1y[i] * ux;
                int within = u_cross_e > 0.0 ? (side0 >= 0.0) & (side1 <= 0.0)
                                             : (side0 <= 0.0) & (side1 >= 0.0);
                if (within) { /* the ray's line crosses at most two edges of a polygon */
                    double t = wxe[i] / u_cross_e;
                    best = (t >= 0.0 && t < best) ? t : best;
                }
            }
        }
        start = end;
    }
    return best > max_range ? INFINITY : best;
}

PyDoc_STRVAR(ray_cast_doc,
"ray_cast(out, origins, directions, max_range, packed, dynamic_circles) -> None\n\n"
"Fill out[i] with the distance along ray i to the first obstacle (inf: none within\n"
"max_range, 0: origin inside an obstacle). origins: 2 floats (shared origin) or (n, 2);\n"
"directions: (n,) [rad]; every array C-contiguous float64.");

static PyObject *py_ray_cast(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "ray_cast expects 6 arguments");
        return NULL;
    }
    F64 out = {0}, org = {0}, dir = {0}, dyn = {0};
    Scene sc;
    double max_range, stack[1024], *prep = stack;
    PyObject *result = NULL;
    if (f64_get(args[0], &out, 1, "out") < 0 || f64_get(args[1], &org, 0, "origins") < 0 ||
        f64_get(args[2], &dir, 0, "directions") < 0 || get_double(args[3], &max_range) < 0 ||
        scene_get(args[4], args[5], &sc, &dyn) < 0) {
        goto done;
    }
    Py_ssize_t n = dir.n;
    if (out.n != n) {
        PyErr_SetString(PyExc_ValueError, "out: needs one entry per direction");
        goto done;
    }
    int shared = org.n == 2;
    if (!shared && org.n != 2 * n) {
        PyErr_SetString(PyExc_ValueError, "origins: expected (2,) or one (x, y) per direction");
        goto done;
    }
    if (sc.nc + sc.nd + sc.ns == 0) {
        for (Py_ssize_t i = 0; i < n; i++) {
            out.data[i] = INFINITY;
        }
        result = Py_NewRef(Py_None);
        goto done;
    }
    if (prep_size(&sc) > (Py_ssize_t)(sizeof(stack) / sizeof(stack[0]))) {
        prep = PyMem_Malloc(sizeof(double) * (size_t)prep_size(&sc));
        if (prep == NULL) {
            PyErr_NoMemory();
            goto done;
        }
    }
    if (shared) {
        int inside = prep_origin(&sc, org.data[0], org.data[1], prep);
        for (Py_ssize_t i = 0; i < n; i++) {
            out.data[i] = inside ? 0.0 : cast_ray(&sc, prep, cos(dir.data[i]),
                                                  sin(dir.data[i]), max_range);
        }
    }
    else {
        for (Py_ssize_t i = 0; i < n; i++) {
            int inside = prep_origin(&sc, org.data[2 * i], org.data[2 * i + 1], prep);
            out.data[i] = inside ? 0.0 : cast_ray(&sc, prep, cos(dir.data[i]),
                                                  sin(dir.data[i]), max_range);
        }
    }
    result = Py_NewRef(Py_None);
done:
    if (prep != stack) {
        PyMem_Free(prep);
    }
    f64_release(&out);
    f64_release(&org);
    f64_release(&dir);
    f64_release(&dyn);
    return result;
}

/* ---------------------------------------------------------------- line of sight */

/* Does the closed segment a-b touch a closed obstacle? Circles: the nearest segment point is
 * within the radius. Polygons: a is inside, or the segment crosses an edge (t, s in [0, 1]),
 * the cast_ray test with the unnormalised direction b - a and max_range |b - a|. */
static int blocked(const Scene *sc, double ax, double ay, double bx, double by)
{
    double dx = bx - ax, dy = by - ay;
    double dd = dx * dx + dy * dy;
    Py_ssize_t m = sc->nc + sc->nd;
    for (Py_ssize_t i = 0; i < m; i++) {
        const double *C = scene_circle(sc, i);
        double fx = C[0] - ax, fy = C[1] - ay;
        if (fx * fx + fy * fy <= C[2] * C[2]) {
            return 1; /* a inside the circle, whatever b is (also a non-finite b) */
        }
        double tau = dd > 0.0 ? clip((fx * dx + fy * dy) / dd, 0.0, 1.0) : 0.0;
        double gx = fx - tau * dx, gy = fy - tau * dy;
        if (gx * gx + gy * gy <= C[2] * C[2]) {
            return 1;
        }
    }
    if (sc->ns == 0) {
        return 0;
    }
    if (inside_polygons_ray(sc, ax, ay)) {
        return 1;
    }
    for (Py_ssize_t i = 0; i < sc->ns; i++) {
        const double *E = sc->edge + EDGE_STRIDE * i;
        double ex = E[4], ey = E[5];
        double d_cross_e = ey * dx - ex * dy;
        if (d_cross_e == 0.0) {
            continue;
        }
        double t = (E[7] - (ey * ax - ex * ay)) / d_cross_e;
        if (!(t >= 0.0 && t <= 1.0)) {
            continue;
        }
        /* s in [0, 1] as signs of the vertex sides, watertight as in cast_ray */
        double side0 = (E[0] - ax) * dy - (E[1] - ay) * dx;
        double side1 = (E[2] - ax) * dy - (E[3] - ay) * dx;
        if (d_cross_e > 0.0 ? (side0 >= 0.0 && side1 <= 0.0) : (side0 <= 0.0 && side1 >= 0.0)) {
            return 1;
        }
    }
    return 0;
}

PyDoc_STRVAR(segment_blocked_doc,
"segment_blocked(a, b, packed, dynamic_circles) -> bool\n\n"
"Does the segment from a to b touch an obstacle (a inside one counts)?");

static PyObject *py_segment_blocked(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "segment_blocked expects 4 arguments");
        return NULL;
    }
    double a[2], b[2];
    Scene sc;
    F64 dyn = {0};
    if (get_coords(args[0], 2, a, "a") < 0 || get_coords(args[1], 2, b, "b") < 0 ||
        scene_get(args[2], args[3], &sc, &dyn) < 0) {
        return NULL;
    }
    int hit = blocked(&sc, a[0], a[1], b[0], b[1]);
    f64_release(&dyn);
    return PyBool_FromLong(hit);
}

/* ------------------------------------------------------------------- distances */

/* Nearest obstacle point of (qx, qy): argmin over circles then edges as the numpy reference
 * (first index wins, nan first), clamped at 0; 0 and the point itself when inside a polygon;
 * inf and nan without primitives. */
static void nearest_point(const Scene *sc, double qx, double qy, double *dist, double *nx,
                          double *ny)
{
    Py_ssize_t k = -1;
    double best = INFINITY, bx = NAN, by = NAN;
    Py_ssize_t m = sc->nc + sc->nd;
    for (Py_ssize_t i = 0; i < m; i++) {
        const double *C = scene_circle(sc, i);
        double dx = qx - C[0], dy = qy - C[1];
        double dc = hypot(dx, dy);
        double d = dc - C[2];
        if (argmin_takes(k, best, d)) {
            double scale = C[2] / np_maximum(dc, C[2]);
            k = i;
            best = d;
            bx = C[0] + dx * scale;
            by = C[1] + dy * scale;
        }
    }
    int inside = 0;
    Py_ssize_t i = 0;
    for (Py_ssize_t p = 0; p < sc->npoly; p++) {
        Py_ssize_t end = POLY_END(sc, p);
        int in_poly = 1;
        for (; i < end; i++) {
            const double *E = sc->edge + EDGE_STRIDE * i;
            double ex = E[4], ey = E[5];
            double wx = qx - E[0], wy = qy - E[1];
            double u = clip((wx * ex + wy * ey) / E[6], 0.0, 1.0);
            double px = E[0] + u * ex, py = E[1] + u * ey;
            double d = hypot(qx - px, qy - py);
            if (argmin_takes(k, best, d)) {
                k = m + i;
                best = d;
                bx = px;
                by = py;
            }
            if (!(ex * wy - ey * wx >= 0.0)) {
                in_poly = 0;
            }
        }
        inside |= in_poly;
    }
    if (k < 0) {
        *dist = INFINITY;
        *nx = NAN;
        *ny = NAN;
    }
    else if (inside) {
        *dist = 0.0;
        *nx = qx;
        *ny = qy;
    }
    else {
        *dist = np_maximum(best, 0.0);
        *nx = bx;
        *ny = by;
    }
}

PyDoc_STRVAR(distance_doc,
"distance(out_dist, out_nearest, points, packed, dynamic_circles) -> None\n\n"
"Fill out_dist (n,) and out_nearest (n, 2) with distance_to_geometry of points (n, 2).");

static PyObject *py_distance(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "distance expects 5 arguments");
        return NULL;
    }
    F64 dist = {0}, near = {0}, pts = {0}, dyn = {0};
    Scene sc;
    PyObject *result = NULL;
    if (f64_get(args[0], &dist, 1, "out_dist") < 0 ||
        f64_get(args[1], &near, 1, "out_nearest") < 0 ||
        f64_get(args[2], &pts, 0, "points") < 0 || scene_get(args[3], args[4], &sc, &dyn) < 0) {
        goto done;
    }
    if (pts.n % 2 != 0 || dist.n != pts.n / 2 || near.n != pts.n) {
        PyErr_SetString(PyExc_ValueError, "points: expected (n, 2) with (n,) and (n, 2) outputs");
        goto done;
    }
    for (Py_ssize_t i = 0; i < dist.n; i++) {
        nearest_point(&sc, pts.data[2 * i], pts.data[2 * i + 1], dist.data + i,
                      near.data + 2 * i, near.data + 2 * i + 1);
    }
    result = Py_NewRef(Py_None);
done:
    f64_release(&dist);
    f64_release(&near);
    f64_release(&pts);
    f64_release(&dyn);
    return result;
}

static PyObject *clearance_tuple(double d, double ox, double oy, double rx, double ry)
{
    return Py_BuildValue("(ddddd)", d, ox, oy, rx, ry);
}

PyDoc_STRVAR(circle_clearance_doc,
"circle_clearance(radius, centre, packed, dynamic_circles) -> (d, ox, oy, rx, ry)\n\n"
"Clearance of a circular robot and the obstacle / robot points (_circle_outline_clearance).");

/* Clearance of a circular robot of the given radius centred at (cx, cy):
 * out = (d, obstacle x, obstacle y, robot x, robot y) as _circle_outline_clearance. */
static void circle_clear(const Scene *sc, double radius, double cx, double cy, double *out)
{
    double dc, ox, oy;
    nearest_point(sc, cx, cy, &dc, &ox, &oy);
    if (!isfinite(dc)) {
        out[0] = INFINITY;
        out[1] = out[2] = out[3] = out[4] = NAN;
    }
    else if (dc <= radius) {
        out[0] = 0.0;
        out[1] = out[3] = ox;
        out[2] = out[4] = oy;
    }
    else {
        double scale = radius / dc;
        out[0] = dc - radius;
        out[1] = ox;
        out[2] = oy;
        out[3] = cx + (ox - cx) * scale;
        out[4] = cy + (oy - cy) * scale;
    }
}

static PyObject *py_circle_clearance(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "circle_clearance expects 4 arguments");
        return NULL;
    }
    double radius, c[2], r[5];
    Scene sc;
    F64 dyn = {0};
    if (get_double(args[0], &radius) < 0 || get_coords(args[1], 2, c, "centre") < 0 ||
        scene_get(args[2], args[3], &sc, &dyn) < 0) {
        return NULL;
    }
    circle_clear(&sc, radius, c[0], c[1], r);
    f64_release(&dyn);
    return clearance_tuple(r[0], r[1], r[2], r[3], r[4]);
}

/* Nearest point of the box |X| <= hx, |Y| <= hy and the distance (_point_box_distance). */
static inline double point_box(double px, double py, double hx, double hy, double *bx,
                               double *by)
{
    *bx = clip(px, -hx, hx);
    *by = clip(py, -hy, hy);
    return hypot(px - *bx, py - *by);
}

/* Separating-axis test of one robot-frame segment against the box (_segments_cross_box). */
static inline int segment_crosses_box(double x0, double y0, double x1, double y1, double hx,
                                      double hy)
{
    double max_x = np_maximum(x0, x1), min_x = np_minimum(x0, x1);
    double max_y = np_maximum(y0, y1), min_y = np_minimum(y0, y1);
    int sep_x = max_x < -hx || min_x > hx;
    int sep_y = max_y < -hy || min_y > hy;
    double nx = y0 - y1, ny = x1 - x0;
    int sep_n = fabs(nx * x0 + ny * y0) > hx * fabs(nx) + hy * fabs(ny);
    return !(sep_x || sep_y || sep_n);
}

/* Liang-Barsky entry point of a segment touching the box (_clip_to_box). */
static void clip_to_box(double x0, double y0, double x1, double y1, double hx, double hy,
                        double *px, double *py)
{
    double t_in = 0.0, t_out = 1.0;
    double start[2] = {x0, y0}, delta[2] = {x1 - x0, y1 - y0}, half[2] = {hx, hy};
    for (int a = 0; a < 2; a++) {
        if (delta[a] == 0.0) {
            continue;
        }
        double t_a = (-half[a] - start[a]) / delta[a], t_b = (half[a] - start[a]) / delta[a];
        t_in = py_max(t_in, py_min(t_a, t_b));
        t_out = py_min(t_out, py_max(t_a, t_b));
    }
    double t = py_min(t_in, t_out);
    *px = x0 + t * delta[0];
    *py = y0 + t * delta[1];
}

PyDoc_STRVAR(rectangle_clearance_doc,
"rectangle_clearance(length, width, pose, packed, dynamic_circles) -> (d, ox, oy, rx, ry)\n\n"
"Exact clearance of a rectangular robot (_rectangle_outline_clearance).");

/* Exact clearance of a rectangular robot (length along X, width along Y) at pose:
 * out = (d, obstacle x, obstacle y, robot x, robot y) as _rectangle_outline_clearance;
 * -1 with MemoryError set when scratch space cannot be had. */
static int rect_clear(const Scene *sc, double length, double width, const double *pose,
                      double *out)
{
    const double hx = 0.5 * length, hy = 0.5 * width;
    const double x = pose[0], y = pose[1], c = cos(pose[2]), s = sin(pose[2]);
    double best_d = INFINITY, rbx = 0.0, rby = 0.0, obx = 0.0, oby = 0.0;
    int have = 0;
    Py_ssize_t m = sc->nc + sc->nd;
    if (m) {
        Py_ssize_t k = -1;
        double key_best = INFINITY, qkx = 0.0, qky = 0.0, bkx = 0.0, bky = 0.0, dk = 0.0, rk = 0.0;
        for (Py_ssize_t i = 0; i < m; i++) {
            const double *C = scene_circle(sc, i);
            double qx = c * (C[0] - x) + s * (C[1] - y);
            double qy = -s * (C[0] - x) + c * (C[1] - y);
            double bx, by;
            double dist = point_box(qx, qy, hx, hy, &bx, &by);
            double key = dist - C[2];
            if (argmin_takes(k, key_best, key)) {
                k = i;
                key_best = key;
                qkx = qx;
                qky = qy;
                bkx = bx;
                bky = by;
                dk = dist;
                rk = C[2];
            }
        }
        if (dk > rk) {
            double scale = rk / dk;
            best_d = dk - rk;
            obx = qkx + (bkx - qkx) * scale;
            oby = qky + (bky - qky) * scale;
        }
        else {
            best_d = 0.0;
            obx = bkx;
            oby = bky;
        }
        rbx = bkx;
        rby = bky;
        have = 1;
    }
    if (sc->ns) {
        Py_ssize_t ns = sc->ns;
        double stack[4 * 64];
        double *pr = ns <= 64 ? stack : PyMem_Malloc(sizeof(double) * 4 * (size_t)ns);
        if (pr == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        /* robot-frame edges: p0', p1' (e' = p1' - p0') */
        for (Py_ssize_t i = 0; i < ns; i++) {
            const double *E = sc->edge + EDGE_STRIDE * i;
            double ax = E[0] - x, ay = E[1] - y, bx = E[2] - x, by = E[3] - y;
            pr[4 * i] = ax * c + ay * s;
            pr[4 * i + 1] = ax * -s + ay * c;
            pr[4 * i + 2] = bx * c + by * s;
            pr[4 * i + 3] = bx * -s + by * c;
        }
        /* every polygon vertex is the start of one of its edges */
        Py_ssize_t kv = -1;
        double dv_best = INFINITY, vbx = 0.0, vby = 0.0;
        for (Py_ssize_t i = 0; i < ns; i++) {
            double bx, by;
            double dv = point_box(pr[4 * i], pr[4 * i + 1], hx, hy, &bx, &by);
            if (argmin_takes(kv, dv_best, dv)) {
                kv = i;
                dv_best = dv;
                vbx = bx;
                vby = by;
            }
        }
        if (dv_best < best_d) {
            best_d = dv_best;
            rbx = vbx;
            rby = vby;
            obx = pr[4 * kv];
            oby = pr[4 * kv + 1];
            have = 1;
        }
        const double corners[4][2] = {{hx, hy}, {-hx, hy}, {-hx, -hy}, {hx, -hy}};
        Py_ssize_t kc = -1;
        double dc_best = INFINITY, cnx = 0.0, cny = 0.0;
        int kc_corner = 0;
        for (int j = 0; j < 4; j++) {
            double cx = corners[j][0], cy = corners[j][1];
            for (Py_ssize_t i = 0; i < ns; i++) {
                double p0x = pr[4 * i], p0y = pr[4 * i + 1];
                double ex = pr[4 * i + 2] - p0x, ey = pr[4 * i + 3] - p0y;
                double wx = cx - p0x, wy = cy - p0y;
                double u = clip((wx * ex + wy * ey) / sc->edge[EDGE_STRIDE * i + 6], 0.0, 1.0);
                double nx = p0x + u * ex, ny = p0y + u * ey;
                double dc = hypot(cx - nx, cy - ny);
                if (argmin_takes(kc, dc_best, dc)) {
                    kc = (Py_ssize_t)j * ns + i;
                    dc_best = dc;
                    cnx = nx;
                    cny = ny;
                    kc_corner = j;
                }
            }
        }
        if (dc_best < best_d) {
            best_d = dc_best;
            rbx = corners[kc_corner][0];
            rby = corners[kc_corner][1];
            obx = cnx;
            oby = cny;
            have = 1;
        }
        if (best_d > 0.0) {
            Py_ssize_t crossing = -1;
            for (Py_ssize_t i = 0; i < ns && crossing < 0; i++) {
                if (segment_crosses_box(pr[4 * i], pr[4 * i + 1], pr[4 * i + 2], pr[4 * i + 3],
                                        hx, hy)) {
                    crossing = i;
                }
            }
            if (crossing >= 0) {
                const double *P = pr + 4 * crossing;
                clip_to_box(P[0], P[1], P[2], P[3], hx, hy, &rbx, &rby);
                best_d = 0.0;
                obx = rbx;
                oby = rby;
                have = 1;
            }
            else {
                /* the robot centre (the robot-frame origin) inside a polygon */
                int centre_inside = 0;
                Py_ssize_t i = 0;
                for (Py_ssize_t p = 0; p < sc->npoly && !centre_inside; p++) {
                    Py_ssize_t end = POLY_END(sc, p);
                    int in_poly = 1;
                    for (; i < end; i++) {
                        double p0x = pr[4 * i], p0y = pr[4 * i + 1];
                        double ex = pr[4 * i + 2] - p0x, ey = pr[4 * i + 3] - p0y;
                        if (!(ey * p0x - ex * p0y >= 0.0)) {
                            in_poly = 0;
                        }
                    }
                    centre_inside = in_poly;
                }
                if (centre_inside) {
                    best_d = 0.0;
                    rbx = rby = obx = oby = 0.0;
                    have = 1;
                }
            }
        }
        if (pr != stack) {
            PyMem_Free(pr);
        }
    }
    if (!have) {
        out[0] = INFINITY;
        out[1] = out[2] = out[3] = out[4] = NAN;
        return 0;
    }
    out[0] = best_d;
    out[1] = c * obx + -s * oby + x;
    out[2] = s * obx + c * oby + y;
    out[3] = c * rbx + -s * rby + x;
    out[4] = s * rbx + c * rby + y;
    return 0;
}

static PyObject *py_rectangle_clearance(PyObject *self, PyObject *const *args,
                                        Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "rectangle_clearance expects 5 arguments");
        return NULL;
    }
    double length, width, pose[3], r[5];
    Scene sc;
    F64 dyn = {0};
    if (get_double(args[0], &length) < 0 || get_double(args[1], &width) < 0 ||
        get_coords(args[2], 3, pose, "pose") < 0 || scene_get(args[3], args[4], &sc, &dyn) < 0) {
        return NULL;
    }
    int status = rect_clear(&sc, length, width, pose, r);
    f64_release(&dyn);
    if (status < 0) {
        return NULL;
    }
    return clearance_tuple(r[0], r[1], r[2], r[3], r[4]);
}

/* ------------------------------------------------------------------- batches */

/* The batched kernels take the worlds of a follow_env.geometry.GeometryBatch: the packed
 * geometries of N worlds concatenated into one float64 buffer with (N + 1,) int64 offsets
 * (world i is doubles offsets[i] .. offsets[i + 1], each the layout above), and the dynamic
 * circles of the N worlds concatenated into one (M, 3) float64 buffer with (N + 1,) int64
 * circle offsets (world i owns rows coffsets[i] .. coffsets[i + 1]), or None and None for no
 * dynamic circles at all. Each world is then queried with the single-world routines above,
 * so row i of a batched answer is the single-world answer bit for bit. */

typedef struct {
    Py_buffer view;
    int held;
    const int64_t *data;
    Py_ssize_t n;
} I64;

typedef struct {
    Py_buffer view;
    int held;
    unsigned char *data;
    Py_ssize_t n;
} U8;

static void i64_release(I64 *b) { view_release(&b->view, &b->held); }

static void u8_release(U8 *b) { view_release(&b->view, &b->held); }

/* A C-contiguous, aligned int64 buffer (numpy int64: format 'l' or 'q'); TypeError otherwise. */
static int i64_get(PyObject *obj, I64 *b, const char *name)
{
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        if (!conversion_error()) {
            return -1;
        }
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous int64 buffer, got %.100s",
                     name, Py_TYPE(obj)->tp_name);
        return -1;
    }
    b->held = 1;
    char f = format_char(b->view.format);
    if (b->view.itemsize != 8 || !(f == 'l' || f == 'q') || ((uintptr_t)b->view.buf & 7u) != 0) {
        i64_release(b);
        PyErr_Format(PyExc_TypeError, "%s: expected an aligned int64 buffer", name);
        return -1;
    }
    b->data = (const int64_t *)b->view.buf;
    b->n = b->view.len / 8;
    return 0;
}

/* A writable C-contiguous bool / uint8 buffer; TypeError otherwise. */
static int u8_get(PyObject *obj, U8 *b, const char *name)
{
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) <
        0) {
        if (!conversion_error()) {
            return -1;
        }
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError,
                     "%s: expected a C-contiguous writable bool buffer, got %.100s", name,
                     Py_TYPE(obj)->tp_name);
        return -1;
    }
    b->held = 1;
    char f = format_char(b->view.format);
    if (b->view.itemsize != 1 || !(f == '?' || f == 'B')) {
        u8_release(b);
        PyErr_Format(PyExc_TypeError, "%s: expected a bool buffer", name);
        return -1;
    }
    b->data = (unsigned char *)b->view.buf;
    b->n = b->view.len;
    return 0;
}

/* The buffers of one batched call and the N scenes they make. */
typedef struct {
    F64 packed, circles;
    I64 offsets, coffsets;
    Scene *scenes;
    Py_ssize_t n;
} Worlds;

static void worlds_release(Worlds *w)
{
    f64_release(&w->packed);
    f64_release(&w->circles);
    i64_release(&w->offsets);
    i64_release(&w->coffsets);
    PyMem_Free(w->scenes);
    w->scenes = NULL;
}

/* Parse (packed, offsets, circles, coffsets) into w->n scenes; every buffer is checked. */
static int worlds_get(PyObject *const *args, Worlds *w)
{
    memset(w, 0, sizeof(*w));
    if (f64_get(args[0], &w->packed, 0, "packed") < 0 ||
        i64_get(args[1], &w->offsets, "offsets") < 0) {
        return -1;
    }
    if (w->offsets.n < 1) {
        PyErr_SetString(PyExc_ValueError, "offsets: expected (N + 1,) offsets");
        return -1;
    }
    w->n = w->offsets.n - 1;
    if (check_offsets(w->offsets.data, w->n, w->packed.n, "offsets") < 0) {
        return -1;
    }
    if ((args[2] == Py_None) != (args[3] == Py_None)) {
        PyErr_SetString(PyExc_ValueError, "circles and circle offsets: both or neither");
        return -1;
    }
    if (args[2] != Py_None) {
        if (f64_get(args[2], &w->circles, 0, "circles") < 0 ||
            i64_get(args[3], &w->coffsets, "circle_offsets") < 0) {
            return -1;
        }
        if (w->circles.n % 3 != 0 || w->coffsets.n != w->n + 1) {
            PyErr_SetString(PyExc_ValueError,
                            "circles: expected (M, 3) circles and (N + 1,) circle offsets");
            return -1;
        }
        if (check_offsets(w->coffsets.data, w->n, w->circles.n / 3, "circle_offsets") < 0) {
            return -1;
        }
    }
    w->scenes = PyMem_Malloc(sizeof(Scene) * (size_t)(w->n > 0 ? w->n : 1));
    if (w->scenes == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < w->n; i++) {
        Scene *sc = w->scenes + i;
        const int64_t *off = w->offsets.data;
        if (scene_parse(w->packed.data + off[i], (Py_ssize_t)(off[i + 1] - off[i]), sc) < 0) {
            return -1;
        }
        if (w->circles.held) {
            const int64_t *coff = w->coffsets.data;
            sc->dyn = w->circles.data + 3 * coff[i];
            sc->nd = (Py_ssize_t)(coff[i + 1] - coff[i]);
        }
    }
    return 0;
}

PyDoc_STRVAR(ray_cast_batch_doc,
"ray_cast_batch(out, origins, directions, max_range, packed, offsets, circles,\n"
"               circle_offsets) -> None\n\n"
"ray_cast in each of N worlds: out (N, k) gets row i of ray_cast(origins[i], directions[i],\n"
"max_range, world i). origins: (N, 2) (one per world) or (N, k, 2); directions (N, k) [rad].");

static PyObject *py_ray_cast_batch(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "ray_cast_batch expects 8 arguments");
        return NULL;
    }
    F64 out = {0}, org = {0}, dir = {0};
    Worlds w = {0};
    double max_range, stack[1024], *prep = stack;
    PyObject *result = NULL;
    if (f64_get(args[0], &out, 1, "out") < 0 || f64_get(args[1], &org, 0, "origins") < 0 ||
        f64_get(args[2], &dir, 0, "directions") < 0 || get_double(args[3], &max_range) < 0 ||
        worlds_get(args + 4, &w) < 0) {
        goto done;
    }
    Py_ssize_t n = w.n;
    if (n == 0) {
        if (out.n != 0 || dir.n != 0 || org.n != 0) {
            PyErr_SetString(PyExc_ValueError, "out, origins, directions: expected empty arrays");
            goto done;
        }
        result = Py_NewRef(Py_None);
        goto done;
    }
    if (dir.n % n != 0 || out.n != dir.n) {
        PyErr_SetString(PyExc_ValueError, "directions, out: expected (N, k) each");
        goto done;
    }
    Py_ssize_t k = dir.n / n;
    int shared = org.n == 2 * n;
    if (!shared && org.n != 2 * n * k) {
        PyErr_SetString(PyExc_ValueError, "origins: expected (N, 2) or (N, k, 2)");
        goto done;
    }
    Py_ssize_t need = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        Py_ssize_t size = prep_size(w.scenes + i);
        need = size > need ? size : need;
    }
    if (need > (Py_ssize_t)(sizeof(stack) / sizeof(stack[0]))) {
        prep = PyMem_Malloc(sizeof(double) * (size_t)need);
        if (prep == NULL) {
            PyErr_NoMemory();
            goto done;
        }
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        const Scene *sc = w.scenes + i;
        const double *d = dir.data + i * k;
        double *o = out.data + i * k;
        if (sc->nc + sc->nd + sc->ns == 0) {
            for (Py_ssize_t j = 0; j < k; j++) {
                o[j] = INFINITY;
            }
            continue;
        }
        if (shared) {
            int inside = prep_origin(sc, org.data[2 * i], org.data[2 * i + 1], prep);
            for (Py_ssize_t j = 0; j < k; j++) {
                o[j] = inside ? 0.0 : cast_ray(sc, prep, cos(d[j]), sin(d[j]), max_range);
            }
        }
        else {
            const double *p = org.data + 2 * i * k;
            for (Py_ssize_t j = 0; j < k; j++) {
                int inside = prep_origin(sc, p[2 * j], p[2 * j + 1], prep);
                o[j] = inside ? 0.0 : cast_ray(sc, prep, cos(d[j]), sin(d[j]), max_range);
            }
        }
    }
    result = Py_NewRef(Py_None);
done:
    if (prep != stack) {
        PyMem_Free(prep);
    }
    f64_release(&out);
    f64_release(&org);
    f64_release(&dir);
    worlds_release(&w);
    return result;
}

PyDoc_STRVAR(segment_blocked_batch_doc,
"segment_blocked_batch(out, a, b, packed, offsets, circles, circle_offsets) -> None\n\n"
"segment_blocked in each of N worlds: out (N,) bool, a and b (N, 2).");

static PyObject *py_segment_blocked_batch(PyObject *self, PyObject *const *args,
                                          Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "segment_blocked_batch expects 7 arguments");
        return NULL;
    }
    U8 out = {0};
    F64 a = {0}, b = {0};
    Worlds w = {0};
    PyObject *result = NULL;
    if (u8_get(args[0], &out, "out") < 0 || f64_get(args[1], &a, 0, "a") < 0 ||
        f64_get(args[2], &b, 0, "b") < 0 || worlds_get(args + 3, &w) < 0) {
        goto done;
    }
    if (out.n != w.n || a.n != 2 * w.n || b.n != 2 * w.n) {
        PyErr_SetString(PyExc_ValueError, "out, a, b: expected (N,), (N, 2) and (N, 2)");
        goto done;
    }
    for (Py_ssize_t i = 0; i < w.n; i++) {
        out.data[i] = (unsigned char)blocked(w.scenes + i, a.data[2 * i], a.data[2 * i + 1],
                                             b.data[2 * i], b.data[2 * i + 1]);
    }
    result = Py_NewRef(Py_None);
done:
    u8_release(&out);
    f64_release(&a);
    f64_release(&b);
    worlds_release(&w);
    return result;
}

PyDoc_STRVAR(clearance_batch_doc,
"clearance_batch(out, shape, a, b, poses, packed, offsets, circles, circle_offsets) -> None\n\n"
"Outline clearance in each of N worlds: out (N, 5) rows (d, ox, oy, rx, ry), poses (N, 3).\n"
"shape 0: a circle of radius a (b unused); 1: a rectangle of length a and width b.");

static PyObject *py_clearance_batch(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "clearance_batch expects 9 arguments");
        return NULL;
    }
    F64 out = {0}, poses = {0};
    Worlds w = {0};
    double a, b;
    PyObject *result = NULL;
    long shape = PyLong_AsLong(args[1]);
    if (shape == -1 && PyErr_Occurred()) {
        return NULL;
    }
    if (shape != 0 && shape != 1) {
        PyErr_SetString(PyExc_ValueError, "shape: expected 0 (circle) or 1 (rectangle)");
        return NULL;
    }
    if (f64_get(args[0], &out, 1, "out") < 0 || get_double(args[2], &a) < 0 ||
        get_double(args[3], &b) < 0 || f64_get(args[4], &poses, 0, "poses") < 0 ||
        worlds_get(args + 5, &w) < 0) {
        goto done;
    }
    if (out.n != 5 * w.n || poses.n != 3 * w.n) {
        PyErr_SetString(PyExc_ValueError, "out, poses: expected (N, 5) and (N, 3)");
        goto done;
    }
    for (Py_ssize_t i = 0; i < w.n; i++) {
        const double *pose = poses.data + 3 * i;
        if (shape == 0) {
            circle_clear(w.scenes + i, a, pose[0], pose[1], out.data + 5 * i);
        }
        else if (rect_clear(w.scenes + i, a, b, pose, out.data + 5 * i) < 0) {
            goto done;
        }
    }
    result = Py_NewRef(Py_None);
done:
    f64_release(&out);
    f64_release(&poses);
    worlds_release(&w);
    return result;
}

/* ----------------------------------------------------------------------- module */

static PyMethodDef methods[] = {
    {"ray_cast", (PyCFunction)(void (*)(void))py_ray_cast, METH_FASTCALL, ray_cast_doc},
    {"segment_blocked", (PyCFunction)(void (*)(void))py_segment_blocked, METH_FASTCALL,
     segment_blocked_doc},
    {"distance", (PyCFunction)(void (*)(void))py_distance, METH_FASTCALL, distance_doc},
    {"circle_clearance", (PyCFunction)(void (*)(void))py_circle_clearance, METH_FASTCALL,
     circle_clearance_doc},
    {"rectangle_clearance", (PyCFunction)(void (*)(void))py_rectangle_clearance, METH_FASTCALL,
     rectangle_clearance_doc},
    {"ray_cast_batch", (PyCFunction)(void (*)(void))py_ray_cast_batch, METH_FASTCALL,
     ray_cast_batch_doc},
    {"segment_blocked_batch", (PyCFunction)(void (*)(void))py_segment_blocked_batch,
     METH_FASTCALL, segment_blocked_batch_doc},
    {"clearance_batch", (PyCFunction)(void (*)(void))py_clearance_batch, METH_FASTCALL,
     clearance_batch_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    "follow_env.geometry_native",
    "Compiled kernels of follow_env.geometry (see that module; numpy is the reference).",
    -1,
    methods,
    NULL,
    NULL,
    NULL,
    NULL,
};

PyMODINIT_FUNC PyInit_geometry_native(void)
{
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL && PyModule_AddIntConstant(mod, "PACK_LAYOUT", PACK_LAYOUT) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
