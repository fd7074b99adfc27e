/* Compiled module 1005 of PatentController (follow_env.controller.motion_native): one tick
 * of the position loops, the twist limits, the kinematic decomposition with the wheel
 * saturation and the head loop of every robot of a batch in one call (patent [0092]-[0116]).
 *
 * The numpy code stays the reference and the caller (PatentController._motion in
 * follow_env/controller/controller.py): _position_loops with _loop_twist (PID.reset /
 * PID.step of follow_env/controller/motion.py), limit_twist, Kinematics.inverse
 * (_rows_times), saturate_wheels, _head_targets and HeadController.step. This file does the
 * same arithmetic in the same order, robot by robot (no robot's numbers depend on another's,
 * in numpy either), so the results are bit-identical:
 *
 * - numpy's maximum / minimum on float64 return the nan operand when there is one and the
 *   second operand when the two compare equal (so maximum(-0.0, 0.0) is 0.0): np_maximum and
 *   np_minimum below are exactly that, and a limit x -> [lo, hi] is always
 *   np.minimum(np.maximum(x, lo), hi), as written in the reference;
 * - cos, atan2 and hypot are the C library's, which numpy's float64 loops call on machines
 *   without AVX-512: at import follow_env.controller.controller checks that this CPU's numpy
 *   cos and arctan2 are the C library's (follow_env.native.libm_differs) and the kernel
 *   against numpy, and uses numpy when either differs;
 * - every sum and product keeps the reference's grouping, e.g. kd * (e - prev) / dt,
 *   dt / (tau + dt), ((t0 * m0) + t1 * m1) + t2 * m2, and e + 0.0 where numpy adds a zero
 *   array (which turns -0.0 into 0.0).
 *
 * (Bit-identical but for a nan's own bits: where two nans meet, numpy's loops give either
 * one's, depending on the batch size and the place in it, so no code can match that.)
 *
 * The parameters come as one float64 array (PatentController._motion_params, MOTION_PARAMS
 * doubles, layout P_* below). The PID states (integral, derivative, previous error, has a
 * previous error) are the PID objects' own (N,) arrays, read and written in place; the twist
 * sent last tick is read, and the new twist, wheel speeds and head set-points are written
 * into the given output arrays.
 *
 * Arguments are checked before anything is written: TypeError for an argument that is not
 * the array the kernel takes (dtype, shape, layout, a read-only state or output; the caller
 * then runs numpy), ValueError when a dt is not > 0 (the reference's error, nothing changed).
 *
 * Plain CPython C API (METH_FASTCALL) and the buffer protocol, no numpy headers. Strict IEEE
 * double arithmetic: no fast-math, no contraction into fused multiply-adds (the pragmas below
 * and -ffp-contract=off from setup.py for gcc).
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

#define ABI 1 /* bump together with controller._MOTION_ABI when the call or the layout changes */

/* The parameter layout (PatentController._motion_params). */
enum {
    P_OMNI,            /* 1: omnidirectional base (X, Y loops), 0: differential (X, Rz) */
    P_FACE_PERSON,     /* motion.face_person (omni only) */
    P_HEADING_GATE,    /* motion.heading_gate (differential only) */
    P_MAX_WHEEL,       /* robot.base.max_wheel_speed [rad/s] */
    P_PID_X,           /* pid_x: kp, ki, kd, out_limit, i_limit, d_filter_tau */
    P_PID_Y = P_PID_X + 6,
    P_PID_RZ = P_PID_Y + 6,
    P_TARGET_DOF = P_PID_RZ + 6, /* robot.head.dof as _head_targets reads it */
    P_PATENT_PITCH,    /* robot.head.pitch_rule == "patent" */
    P_PIVOT,           /* robot.head.pivot (bx, by, bz) [m] */
    P_HEAD_DOF = P_PIVOT + 3, /* HeadController.head.dof */
    P_HEAD_KP,         /* HeadController.kp [1/s] */
    P_MAX_RATE,        /* HeadController.head.max_rate [rad/s] */
    P_FIXED_PITCH,     /* HeadController.head.fixed_pitch [rad] */
    P_YAW_LIMITS,      /* HeadController.head.yaw_limits (lo, hi) [rad] */
    P_PITCH_LIMITS = P_YAW_LIMITS + 2, /* HeadController.head.pitch_limits (lo, hi) [rad] */
    MOTION_PARAMS = P_PITCH_LIMITS + 2
};

/* ------------------------------------------------------------------------- numpy's rules */

/* np.minimum(np.maximum(x, lo), hi) */
static inline double limit(double x, double lo, double hi)
{
    return np_minimum(np_maximum(x, lo), hi);
}

/* ------------------------------------------------------------------------- position loops */

typedef struct {
    double kp, ki, kd, out_limit, i_limit, tau;
} Gains;

/* One PID's state arrays (PID.integral, .derivative, ._prev_error, ._has_prev), (N,) each. */
typedef struct {
    double *integral, *derivative, *prev;
    unsigned char *has_prev;
} Loop;

static Gains gains_at(const double *p)
{
    Gains g = {p[0], p[1], p[2], p[3], p[4], p[5]};
    return g;
}

/* PID.reset of loop i. */
static void loop_reset(const Loop *s, Py_ssize_t i)
{
    s->integral[i] = 0.0;
    s->derivative[i] = 0.0;
    s->prev[i] = 0.0;
    s->has_prev[i] = 0;
}

/* PID.step of loop i: the saturated output for the error e, dt [s] > 0. */
static double loop_step(const Gains *g, const Loop *s, Py_ssize_t i, double e, double dt)
{
    if (g->kd > 0.0) {
        double raw = g->kd * (e - s->prev[i]) / dt;
        double d = s->derivative[i];
        double filtered = raw;
        if (g->tau > 0.0) {
            double alpha = dt / (g->tau + dt);
            filtered = d + alpha * (raw - d);
        }
        if (s->has_prev[i]) { /* no derivative on the first step (no kick) */
            s->derivative[i] = filtered;
        }
    }
    s->prev[i] = e + 0.0;
    s->has_prev[i] = 1;
    double proportional = g->kp * e;
    double integral = s->integral[i];
    double derivative = s->derivative[i];
    /* clamping anti-windup: integrate at most up to the output limit, never further out */
    double headroom_hi = np_maximum(integral, g->out_limit - proportional - derivative);
    double headroom_lo = np_minimum(integral, -g->out_limit - proportional - derivative);
    double v = limit(integral + g->ki * e * dt, headroom_lo, headroom_hi);
    v = limit(v, -g->i_limit, g->i_limit);
    s->integral[i] = v;
    double u = proportional + v + derivative;
    return limit(u, -g->out_limit, g->out_limit);
}

/* ------------------------------------------------------------------------- head loop */

/* HeadController._joint: one joint's next angle [rad]. */
static double joint(double target, double angle, double lo, double hi, double kp,
                    double max_rate, double dt)
{
    angle = limit(angle, lo, hi);
    double error = limit(target, lo, hi) - angle;
    double max_step = max_rate * dt;
    double move = error * np_minimum(kp * dt, 1.0);
    move = limit(move, -max_step, max_step);
    double moved = limit(angle + move, lo, hi);
    return isfinite(target) ? moved : angle;
}

/* ------------------------------------------------------------------------- arguments */

enum { F64_IN, BOOL_IN, F64_STATE, BOOL_STATE, F64_OUT };

#define ROWS_N (-1) /* one row per robot */
#define COLS_W (-2) /* one column per wheel (matrix_t's columns) */
#define FLAT 0      /* a 1-D array */

typedef struct {
    const char *name;
    int kind;
    Py_ssize_t rows; /* ROWS_N or a fixed count */
    Py_ssize_t cols; /* FLAT, COLS_W or a fixed count */
} Spec;

/* The arguments of tick, in order. */
static const Spec SPECS[] = {
    {"params", F64_IN, MOTION_PARAMS, FLAT},
    {"matrix_t", F64_IN, 3, COLS_W},
    {"v_max", F64_IN, 3, FLAT},
    {"a_max", F64_IN, 3, FLAT},
    {"p12", F64_IN, ROWS_N, 2},
    {"following", BOOL_IN, ROWS_N, FLAT},
    {"enabled", BOOL_IN, ROWS_N, FLAT},
    {"person", F64_IN, ROWS_N, 2},
    {"person_z", F64_IN, ROWS_N, FLAT},
    {"head_yaw", F64_IN, ROWS_N, FLAT},
    {"head_pitch", F64_IN, ROWS_N, FLAT},
    {"dt", F64_IN, ROWS_N, FLAT},
    {"twist_prev", F64_IN, ROWS_N, 3},
    {"x_integral", F64_STATE, ROWS_N, FLAT},
    {"x_derivative", F64_STATE, ROWS_N, FLAT},
    {"x_prev_error", F64_STATE, ROWS_N, FLAT},
    {"x_has_prev", BOOL_STATE, ROWS_N, FLAT},
    {"y_integral", F64_STATE, ROWS_N, FLAT},
    {"y_derivative", F64_STATE, ROWS_N, FLAT},
    {"y_prev_error", F64_STATE, ROWS_N, FLAT},
    {"y_has_prev", BOOL_STATE, ROWS_N, FLAT},
    {"rz_integral", F64_STATE, ROWS_N, FLAT},
    {"rz_derivative", F64_STATE, ROWS_N, FLAT},
    {"rz_prev_error", F64_STATE, ROWS_N, FLAT},
    {"rz_has_prev", BOOL_STATE, ROWS_N, FLAT},
    {"twist", F64_OUT, ROWS_N, 3},
    {"wheels", F64_OUT, ROWS_N, COLS_W},
    {"head", F64_OUT, ROWS_N, 2},
};

enum {
    A_PARAMS, A_MATRIX_T, A_V_MAX, A_A_MAX, A_P12, A_FOLLOWING, A_ENABLED, A_PERSON,
    A_PERSON_Z, A_HEAD_YAW, A_HEAD_PITCH, A_DT, A_TWIST_PREV, A_X, A_Y = A_X + 4,
    A_RZ = A_Y + 4, A_TWIST = A_RZ + 4, A_WHEELS, A_HEAD, N_ARGS
};

/* One argument: its view and its strides [bytes] (1-D: s1 = 0). */
typedef struct {
    Py_buffer view;
    int held;
    char *buf;
    Py_ssize_t s0, s1;
} Arr;

#define F(a, i) (*(const double *)((a).buf + (i) * (a).s0))
#define F2(a, i, j) (*(const double *)((a).buf + (i) * (a).s0 + (j) * (a).s1))
#define B(a, i) (*(const unsigned char *)((a).buf + (i) * (a).s0))

/* Take argument k: the buffer, its dtype and layout (inputs may be strided views, states and
 * outputs must be C-contiguous and writable); its shape is checked by the caller. */
static int arr_get(PyObject *obj, Arr *a, const Spec *spec)
{
    int writable = spec->kind == F64_STATE || spec->kind == BOOL_STATE || spec->kind == F64_OUT;
    int boolean = spec->kind == BOOL_IN || spec->kind == BOOL_STATE;
    const char *dtype = boolean ? "bool" : "float64";
    int flags = writable ? (PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE)
                         : (PyBUF_STRIDES | PyBUF_FORMAT);
    a->held = 0;
    if (PyObject_GetBuffer(obj, &a->view, flags) < 0) {
        if (!conversion_error()) {
            return -1; /* MemoryError, KeyboardInterrupt, ...: keep it */
        }
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "tick: %s must be a %s%s array, got %.100s", spec->name,
                     writable ? "C-contiguous writable " : "", dtype, Py_TYPE(obj)->tp_name);
        return -1;
    }
    a->held = 1;
    Py_ssize_t size = boolean ? 1 : 8;
    int ndim = spec->cols == FLAT ? 1 : 2;
    int ok = a->view.itemsize == size && format_char(a->view.format) == (boolean ? '?' : 'd') &&
             ((uintptr_t)a->view.buf % (uintptr_t)size) == 0 && a->view.ndim == ndim;
    for (int k = 0; ok && k < ndim; k++) {
        ok = a->view.strides[k] % size == 0;
    }
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "tick: %s must be an aligned %s array with %d axes",
                     spec->name, dtype, ndim);
        return -1;
    }
    a->buf = (char *)a->view.buf;
    a->s0 = a->view.strides[0];
    a->s1 = ndim == 2 ? a->view.strides[1] : 0;
    return 0;
}

/* ------------------------------------------------------------------------- the tick */

PyDoc_STRVAR(tick_doc,
"tick(params, matrix_t, v_max, a_max, p12, following, enabled, person, person_z, head_yaw,\n"
"     head_pitch, dt, twist_prev, x_integral, x_derivative, x_prev_error, x_has_prev,\n"
"     y_integral, ..., rz_has_prev, twist, wheels, head) -> None\n\n"
"Module 1005 of one tick for N robots, as PatentController's numpy path: the position loops\n"
"on p12 (N, 2) (reset where not following / not enabled, before and after the step), the\n"
"twist limits against twist_prev (N, 3), the wheel speeds through matrix_t (3, W) scaled\n"
"under the wheel limit, and the head set-points. params: the (MOTION_PARAMS,) layout of\n"
"PatentController._motion_params; v_max, a_max (3,); following, enabled (N,) bool; person\n"
"(N, 2) [m]; person_z, head_yaw, head_pitch [m, rad, rad] and dt [s] (N,); the PID states\n"
"(N,) float64 / bool, updated in place; writes twist (N, 3), wheels (N, W) and head (N, 2).\n"
"Inputs may be strided; states and outputs are C-contiguous and writable. TypeError for an\n"
"argument of another dtype, shape or layout, ValueError when a dt is not > 0; nothing is\n"
"written then.");

static PyObject *py_tick(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != N_ARGS) {
        PyErr_Format(PyExc_TypeError, "tick expects %d arguments, got %zd", (int)N_ARGS, nargs);
        return NULL;
    }
    Arr a[N_ARGS];
    for (int k = 0; k < N_ARGS; k++) {
        a[k].held = 0;
    }
    PyObject *result = NULL;
    Py_ssize_t n = -1, w = -1;
    for (int k = 0; k < N_ARGS; k++) {
        const Spec *spec = &SPECS[k];
        if (arr_get(args[k], &a[k], spec) < 0) {
            goto done;
        }
        const Py_ssize_t *shape = a[k].view.shape;
        if (spec->rows == ROWS_N && n < 0) {
            n = shape[0];
        }
        if (spec->cols == COLS_W && w < 0) {
            w = shape[1];
        }
        Py_ssize_t rows = spec->rows == ROWS_N ? n : spec->rows;
        Py_ssize_t cols = spec->cols == COLS_W ? w : spec->cols;
        if (shape[0] != rows || (spec->cols != FLAT && shape[1] != cols)) {
            if (spec->cols == FLAT) {
                PyErr_Format(PyExc_TypeError, "tick: %s must have shape (%zd,), got (%zd,)",
                             spec->name, rows, shape[0]);
            }
            else {
                PyErr_Format(PyExc_TypeError, "tick: %s must have shape (%zd, %zd), got "
                             "(%zd, %zd)", spec->name, rows, cols, shape[0], shape[1]);
            }
            goto done;
        }
    }
    const Arr dt = a[A_DT];
    for (Py_ssize_t i = 0; i < n; i++) {
        if (!(F(dt, i) > 0.0)) { /* motion._check_dt, before anything changes */
            PyErr_Format(PyExc_ValueError, "dt: must be > 0 [s], got %S", args[A_DT]);
            goto done;
        }
    }

    const double *p = (const double *)a[A_PARAMS].buf;
    const Gains gx = gains_at(p + P_PID_X), gy = gains_at(p + P_PID_Y),
                grz = gains_at(p + P_PID_RZ);
    Loop loops[3];
    for (int l = 0; l < 3; l++) {
        int base = A_X + 4 * l;
        loops[l].integral = (double *)a[base].buf;
        loops[l].derivative = (double *)a[base + 1].buf;
        loops[l].prev = (double *)a[base + 2].buf;
        loops[l].has_prev = (unsigned char *)a[base + 3].buf;
    }
    const Loop *lx = &loops[0], *ly = &loops[1], *lrz = &loops[2];
    const int omni = p[P_OMNI] != 0.0, face_person = p[P_FACE_PERSON] != 0.0,
              heading_gate = p[P_HEADING_GATE] != 0.0, patent_pitch = p[P_PATENT_PITCH] != 0.0;
    const double max_wheel = p[P_MAX_WHEEL], target_dof = p[P_TARGET_DOF],
                 head_dof = p[P_HEAD_DOF], head_kp = p[P_HEAD_KP], max_rate = p[P_MAX_RATE];
    const double bx = p[P_PIVOT], by = p[P_PIVOT + 1], bz = p[P_PIVOT + 2];
    const Arr m = a[A_MATRIX_T], v_max = a[A_V_MAX], a_max = a[A_A_MAX], p12 = a[A_P12],
              person = a[A_PERSON];
    double *twist = (double *)a[A_TWIST].buf, *wheels = (double *)a[A_WHEELS].buf,
           *head = (double *)a[A_HEAD].buf;

    for (Py_ssize_t i = 0; i < n; i++) {
        const double h = F(dt, i);
        const int rest = !B(a[A_FOLLOWING], i), enabled = B(a[A_ENABLED], i) != 0;
        const double px = F2(person, i, 0), py = F2(person, i, 1);
        const int known = isfinite(px) && isfinite(py);

        /* _loop_twist: from loops reset where not following (X, Y) / stopped (Rz) */
        if (rest) {
            loop_reset(lx, i);
            loop_reset(ly, i);
        }
        if (!enabled) {
            loop_reset(lrz, i);
        }
        double cmd[3] = {0.0, 0.0, 0.0};
        if (omni) {
            cmd[0] = loop_step(&gx, lx, i, F2(p12, i, 0), h);
            cmd[1] = loop_step(&gy, ly, i, F2(p12, i, 1), h);
            if (face_person) { /* turn toward the person (not in Example 1 [0102]) */
                if (known && enabled) {
                    cmd[2] = loop_step(&grz, lrz, i, atan2(py, px), h);
                }
                else {
                    loop_reset(lrz, i); /* numpy steps this loop, then resets it */
                }
            }
        }
        else {
            /* the heading set-point saturates at +-pi (never wraps) */
            double e_rz = limit(F2(p12, i, 1), -Py_MATH_PI, Py_MATH_PI);
            double vx = loop_step(&gx, lx, i, F2(p12, i, 0), h);
            if (heading_gate && vx > 0.0) { /* turn toward the set-point before driving */
                vx = vx * np_maximum(cos(e_rz), 0.0);
            }
            cmd[0] = vx;
            cmd[2] = loop_step(&grz, lrz, i, e_rz, h);
        }
        /* _position_loops: reset again, so a target's first tick is a loop's first */
        if (rest) {
            loop_reset(lx, i);
            loop_reset(ly, i);
        }
        if (!enabled) {
            loop_reset(lrz, i);
        }

        /* limit_twist: acceleration, then speed, axis by axis ([0096]) */
        double *v = twist + 3 * i;
        for (int k = 0; k < 3; k++) {
            double prev = F2(a[A_TWIST_PREV], i, k);
            double step = F(a_max, k) * h;
            double dv = limit(cmd[k] - prev, -step, step);
            v[k] = limit(prev + dv, -F(v_max, k), F(v_max, k));
        }

        /* Kinematics.inverse (_rows_times, rows summed in order) and saturate_wheels */
        double *omega = wheels + w * i;
        double peak = 0.0;
        for (Py_ssize_t j = 0; j < w; j++) {
            double s = v[0] * F2(m, 0, j);
            s = s + v[1] * F2(m, 1, j);
            s = s + v[2] * F2(m, 2, j);
            omega[j] = s;
            peak = np_maximum(peak, fabs(s));
        }
        double scale = peak > max_wheel ? max_wheel / peak : 1.0;
        for (Py_ssize_t j = 0; j < w; j++) {
            omega[j] = omega[j] * scale;
        }

        /* _head_targets ([0108]-[0116]) and HeadController.step */
        const double yaw = F(a[A_HEAD_YAW], i), pitch = F(a[A_HEAD_PITCH], i);
        double yaw_target = known ? atan2(py - by, px - bx) : yaw; /* [0110], from the pivot */
        double pitch_target = pitch;
        if (target_dof == 2.0) {
            double z = F(a[A_PERSON_Z], i);
            const int has_z = known && isfinite(z);
            if (has_z) {
                if (patent_pitch) { /* [0115] Ry = arctan(X / Z), literally */
                    pitch_target = atan2(px, z);
                }
                else {
                    double horizontal = np_maximum(hypot(px - bx, py - by), 1e-3);
                    pitch_target = atan2(z - bz, horizontal);
                }
            }
        }
        head[2 * i] = head_dof >= 1.0
                          ? joint(yaw_target, yaw, p[P_YAW_LIMITS], p[P_YAW_LIMITS + 1],
                                  head_kp, max_rate, h)
                          : 0.0;
        head[2 * i + 1] = head_dof >= 2.0
                              ? joint(pitch_target, pitch, p[P_PITCH_LIMITS],
                                      p[P_PITCH_LIMITS + 1], head_kp, max_rate, h)
                              : p[P_FIXED_PITCH];
    }
    result = Py_NewRef(Py_None);
done:
    for (int k = 0; k < N_ARGS; k++) {
        view_release(&a[k].view, &a[k].held);
    }
    return result;
}

/* ----------------------------------------------------------------------- module */

static PyMethodDef methods[] = {
    {"tick", (PyCFunction)(void (*)(void))py_tick, METH_FASTCALL, tick_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    "follow_env.controller.motion_native",
    "Compiled module 1005 of PatentController (see follow_env.controller.controller; numpy is "
    "the reference).",
    -1,
    methods,
    NULL,
    NULL,
    NULL,
    NULL,
};

PyMODINIT_FUNC PyInit_motion_native(void)
{
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL && (PyModule_AddIntConstant(mod, "ABI", ABI) < 0 ||
                        PyModule_AddIntConstant(mod, "MOTION_PARAMS", MOTION_PARAMS) < 0)) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
