/* Compiled period loop of follow_env.world: the physics steps of one control period of every
 * world of a batch in one call (docs/batching.md), the same arithmetic in the same order as
 * the Python reference World._advance (with KinematicAgent.move_to, RobotBody.steer,
 * RobotBody.clamp_speed, RobotBody.position and RobotBody.sync_control), so the results are
 * bit-identical.
 *
 * Chipmunk is called directly, through the addresses of the functions of pymunk's own cffi
 * module (pymunk.cp), handed over once by init(); the spaces and bodies are the
 * Chipmunk pointers of the pymunk objects (Space._space, Body._body). No Chipmunk header and
 * no link against Chipmunk: cpVect is struct {double x, y;} passed by value and cpFloat is
 * double (follow_env.world.physics checks both sizes before calling init).
 *
 * The contact callbacks of the worlds are Python functions Chipmunk calls from inside
 * cpSpaceStep: the loop holds the GIL throughout and sets the world's physics clock (its
 * row of BatchState.t_physics, which the callbacks read) before every step, as the
 * reference does. Everything else a period reads and writes is in arrays: the walkers'
 * rows (KinematicAgent: x, y, path length, max speed), the robot's path (BatchState.path)
 * and contact counters (BatchState.counts), so the loop touches no Python attribute.
 *
 * Plain CPython C API (METH_FASTCALL) and the buffer protocol, no numpy headers. Strict IEEE
 * double arithmetic: no fast-math, no contraction into fused multiply-adds (the pragmas below
 * and -ffp-contract=off from setup.py for gcc). Lengths are sqrt(dx * dx + dy * dy), which
 * the Python reference computes in the same order (not math.hypot, whose algorithm differs
 * from C's hypot).
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "../native_buffers.h"

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(_MSC_VER)
#pragma fp_contract(off)
#endif

#define ABI 6 /* bump together with follow_env.world.physics._ABI when the call changes */
#define SAVED_ROBOT 10 /* x, y, angle, vx, vy, w, path length, collisions, person, touching */
#define SAVED_AGENT 7  /* x, y, path length, body x, body y, body vx, body vy */
#define STATE_COLUMNS 8 /* x, y, angle, vx, vy, w of the base, x, y of the person */
#define WALKER_COLUMNS 4 /* x, y, path length, max speed (KinematicAgent) */
#define PATH_COLUMNS 4 /* path length, x, y it was last summed at, person's path length */
#define COUNT_COLUMNS 3 /* collisions, person collisions, touching (BatchState.counts) */

enum { OK = 0, BAD_TRAJECTORY = 1, BAD_WHEELS = 2, BAD_STATE = 3 };

/* ------------------------------------------------------------------------- Chipmunk */

typedef struct {
    double x, y;
} cpVect;

typedef void (*SpaceStepFn)(void *, double);
typedef double (*GetDoubleFn)(void *);
typedef void (*SetDoubleFn)(void *, double);
typedef cpVect (*GetVectFn)(void *);
typedef void (*SetVectFn)(void *, cpVect);

static struct {
    SpaceStepFn space_step;
    GetDoubleFn get_angle;
    SetDoubleFn set_angle;
    GetVectFn get_position;
    SetVectFn set_position;
    GetVectFn get_velocity;
    SetVectFn set_velocity;
    GetDoubleFn get_angular_velocity;
    SetDoubleFn set_angular_velocity;
    int ready;
} cp;

#define N_FUNCTIONS 9
static const char *const function_names[N_FUNCTIONS] = {
    "cpSpaceStep",         "cpBodyGetAngle",    "cpBodySetAngle",
    "cpBodyGetPosition",   "cpBodySetPosition", "cpBodyGetVelocity",
    "cpBodySetVelocity",   "cpBodyGetAngularVelocity", "cpBodySetAngularVelocity",
};

/* ------------------------------------------------------------------------- buffers */

typedef struct {
    Py_buffer view;
    int held;
} Buf;

static void buf_release(Buf *b) { view_release(&b->view, &b->held); }

/* A C-contiguous, aligned 8-byte buffer of kind 'd' (float64), 'u' (uint64) or 'i' (int64)
 * with ndim dimensions; shape[k] >= 0 must match, -1 is anything. TypeError for the wrong
 * type or dtype, ValueError for the wrong shape. */
static int buf_get(PyObject *obj, Buf *b, char kind, int writable, int ndim,
                   const Py_ssize_t *shape, const char *name)
{
    static const char *const kinds[] = {"float64", "uint64", "int64"};
    const char *kind_name = kinds[kind == 'd' ? 0 : (kind == 'u' ? 1 : 2)];
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) {
        if (!conversion_error()) {
            return -1; /* MemoryError, KeyboardInterrupt, ...: keep it */
        }
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous%s %s array, got %.100s", name,
                     writable ? " writable" : "", kind_name, Py_TYPE(obj)->tp_name);
        return -1;
    }
    b->held = 1;
    char f = format_char(b->view.format);
    int format_ok = kind == 'd' ? f == 'd' : (kind == 'u' ? (f == 'L' || f == 'Q')
                                                          : (f == 'l' || f == 'q'));
    if (b->view.itemsize != 8 || !format_ok || ((uintptr_t)b->view.buf & 7u) != 0) {
        buf_release(b);
        PyErr_Format(PyExc_TypeError, "%s: expected an aligned %s array", name, kind_name);
        return -1;
    }
    int shape_ok = b->view.ndim == ndim;
    for (int k = 0; shape_ok && k < ndim; k++) {
        shape_ok = shape[k] < 0 || b->view.shape[k] == shape[k];
    }
    if (!shape_ok) {
        buf_release(b);
        PyErr_Format(PyExc_ValueError, "%s: wrong shape (ndim %d expected)", name, ndim);
        return -1;
    }
    return 0;
}

/* ------------------------------------------------------------------------- init */

PyDoc_STRVAR(init_doc,
"init(addresses) -> None\n\n"
"The addresses (ints) of the Chipmunk functions named in FUNCTIONS, in that order, taken from\n"
"pymunk's cffi module; advance raises RuntimeError until this was called.");

/* The n addresses (ints) of the functions ``names`` from the sequence ``arg``. */
static int read_addresses(PyObject *arg, void **address, const char *const *names, int n,
                          const char *who)
{
    PyObject *seq = PySequence_Fast(arg, "expected a sequence of addresses");
    if (seq == NULL) {
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "%s: expected %d addresses", who, n);
        return -1;
    }
    for (int k = 0; k < n; k++) {
        unsigned long long a = PyLong_AsUnsignedLongLong(PySequence_Fast_GET_ITEM(seq, k));
        if (a == (unsigned long long)-1 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
        if (a == 0) {
            Py_DECREF(seq);
            PyErr_Format(PyExc_ValueError, "%s: null address for %s", who, names[k]);
            return -1;
        }
        address[k] = (void *)(uintptr_t)a;
    }
    Py_DECREF(seq);
    return 0;
}

static PyObject *py_init(PyObject *self, PyObject *arg)
{
    (void)self;
    void *address[N_FUNCTIONS];
    if (read_addresses(arg, address, function_names, N_FUNCTIONS, "init") < 0) {
        return NULL;
    }
    cp.space_step = (SpaceStepFn)address[0];
    cp.get_angle = (GetDoubleFn)address[1];
    cp.set_angle = (SetDoubleFn)address[2];
    cp.get_position = (GetVectFn)address[3];
    cp.set_position = (SetVectFn)address[4];
    cp.get_velocity = (GetVectFn)address[5];
    cp.set_velocity = (SetVectFn)address[6];
    cp.get_angular_velocity = (GetDoubleFn)address[7];
    cp.set_angular_velocity = (SetDoubleFn)address[8];
    cp.ready = 1;
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------------- the period */

/* One world's period; status[0..2] = (code, index, agent). ``walkers`` (n_agents, 4), ``path``
 * (3,) and ``t_physics`` are the world's rows, written back only when the period completes
 * (the clock excepted: it is the time of the step being taken); ``counts`` (3,) is read. */
static void run_world(double *walkers, double *path, double *t_physics, const int64_t *counts,
                      void *space, void *body, void *control, void *const *agent_bodies,
                      Py_ssize_t n_agents, const double *twists, const int64_t *keys,
                      Py_ssize_t n_keys, const double *points, double t0, double h,
                      double max_speed, double max_spin, double *saved, double *agent_saved,
                      double *scratch, int64_t *status, double *state, double *circles)
{
    /* saved state of the start of the period (World._save) */
    cpVect p = cp.get_position(body), v = cp.get_velocity(body);
    double length = path[0], rx = path[1], ry = path[2];
    saved[0] = p.x;
    saved[1] = p.y;
    saved[2] = cp.get_angle(body);
    saved[3] = v.x;
    saved[4] = v.y;
    saved[5] = cp.get_angular_velocity(body);
    saved[6] = length;
    saved[7] = (double)counts[0];
    saved[8] = (double)counts[1];
    saved[9] = (double)counts[2];
    /* scratch per agent: x, y, path length, max speed */
    memcpy(scratch, walkers, sizeof(double) * WALKER_COLUMNS * (size_t)n_agents);
    for (Py_ssize_t a = 0; a < n_agents; a++) {
        const double *s = scratch + WALKER_COLUMNS * a;
        double *out = agent_saved + SAVED_AGENT * a;
        cpVect q = cp.get_position(agent_bodies[a]), u = cp.get_velocity(agent_bodies[a]);
        out[0] = s[0];
        out[1] = s[1];
        out[2] = s[2];
        out[3] = q.x;
        out[4] = q.y;
        out[5] = u.x;
        out[6] = u.y;
    }
    status[0] = OK;
    status[1] = 0;
    status[2] = 0;
    int64_t start = 0;
    for (Py_ssize_t j = 0; j < n_keys; j++) {
        int64_t key = keys[j];
        const double *pts = points + 2 * n_agents * j;
        for (Py_ssize_t a = 0; a < n_agents; a++) {
            if (!(isfinite(pts[2 * a]) && isfinite(pts[2 * a + 1]))) {
                status[0] = BAD_TRAJECTORY;
                status[1] = j;
                status[2] = a;
                return;
            }
        }
        /* KinematicAgent.move_to(x1, y1, chord) */
        double chord = (double)(key - start) * h;
        for (Py_ssize_t a = 0; a < n_agents; a++) {
            double *s = scratch + WALKER_COLUMNS * a;
            double x1 = pts[2 * a], y1 = pts[2 * a + 1];
            double dx = x1 - s[0], dy = y1 - s[1];
            double step = sqrt(dx * dx + dy * dy);
            double scale = 1.0 / chord;
            if (step * scale > s[3]) {
                scale = s[3] / step;
            }
            cpVect at = {s[0], s[1]}, vel = {dx * scale, dy * scale};
            cp.set_position(agent_bodies[a], at);
            cp.set_velocity(agent_bodies[a], vel);
            s[2] += step;
            s[0] = x1;
            s[1] = y1;
        }
        for (int64_t k = start; k < key; k++) {
            *t_physics = t0 + (double)(k + 1) * h;
            const double *tw = twists + 3 * k;
            double vx = tw[0], vy = tw[1], wz = tw[2];
            if (!isfinite(vx + vy + wz)) {
                status[0] = BAD_WHEELS;
                status[1] = k;
                return;
            }
            /* RobotBody.steer */
            double heading = cp.get_angle(body) + 0.5 * wz * h;
            double c = cos(heading), s = sin(heading);
            cpVect cv = {c * vx - s * vy, s * vx + c * vy};
            cp.set_velocity(control, cv);
            cp.set_angular_velocity(control, wz);
            cp.space_step(space, h);
            /* RobotBody.clamp_speed */
            cpVect bv = cp.get_velocity(body);
            double bvx = bv.x, bvy = bv.y;
            double speed = sqrt(bvx * bvx + bvy * bvy);
            if (speed > max_speed) {
                double scale = max_speed / speed;
                bvx = bvx * scale;
                bvy = bvy * scale;
                cpVect clamped = {bvx, bvy};
                cp.set_velocity(body, clamped);
            }
            double bw = cp.get_angular_velocity(body);
            if (fabs(bw) > max_spin) {
                bw = copysign(max_spin, bw);
                cp.set_angular_velocity(body, bw);
            }
            /* RobotBody.position and the path length */
            cpVect bp = cp.get_position(body);
            double x = bp.x, y = bp.y, angle = cp.get_angle(body);
            if (!isfinite(x + y + angle + bvx + bvy + bw)) {
                status[0] = BAD_STATE;
                status[1] = k;
                return;
            }
            double ex = x - rx, ey = y - ry;
            length += sqrt(ex * ex + ey * ey);
            rx = x;
            ry = y;
        }
        start = key;
    }
    /* the period is done: write the state back, RobotBody.sync_control */
    memcpy(walkers, scratch, sizeof(double) * WALKER_COLUMNS * (size_t)n_agents);
    path[0] = length;
    path[1] = rx;
    path[2] = ry;
    if (n_agents > 0) {
        path[3] = scratch[2]; /* the person's (agent 0) path length */
    }
    /* the world's row of the batch's state: RobotBody.position, RobotBody.velocity and the
     * person's (x, y) (agent 0) */
    cpVect bp = cp.get_position(body), bv = cp.get_velocity(body);
    double angle = cp.get_angle(body);
    state[0] = bp.x;
    state[1] = bp.y;
    state[2] = angle;
    state[3] = bv.x;
    state[4] = bv.y;
    state[5] = cp.get_angular_velocity(body);
    if (n_agents > 0) {
        state[6] = scratch[0];
        state[7] = scratch[1];
    }
    cp.set_position(control, bp);
    cp.set_angle(control, angle);
    /* the pedestrians' circles (cx, cy, radius) where they stand: agents 1.. */
    for (Py_ssize_t a = 1; a < n_agents; a++) {
        circles[3 * (a - 1)] = scratch[WALKER_COLUMNS * a];
        circles[3 * (a - 1) + 1] = scratch[WALKER_COLUMNS * a + 1];
    }
}

/* A time argument [s] as a double into *out: -1 with the error set unless it is a finite
 * number > 0. */
static int positive_time(PyObject *arg, const char *name, double *out)
{
    double value = PyFloat_AsDouble(arg);
    if (value == -1.0 && PyErr_Occurred()) {
        return -1;
    }
    if (!(value > 0.0 && isfinite(value))) {
        PyErr_Format(PyExc_ValueError, "%s: must be finite and > 0", name);
        return -1;
    }
    *out = value;
    return 0;
}

PyDoc_STRVAR(advance_doc,
"advance(walkers, handles, agent_handles, agent_offsets, twists, keys, tables, key_next, t,\n"
"        duration, h, limits, saved, agent_saved, status, rows, state, path, t_physics,\n"
"        counts, circles, circle_offsets) -> None\n\n"
"One control period of M worlds (World._advance, then RobotBody.sync_control and the\n"
"clock, key table and pedestrian circles moved on, on success).\n"
"walkers: list of M writable float64 arrays (a_i, 4), each world's walkers (x, y, path\n"
"length [m], max speed [m/s]); handles (M, 3) uint64 (space, robot body, control body);\n"
"agent_handles (A,) uint64, the bodies of the worlds' _agents, world i's in\n"
"agent_offsets[i]:agent_offsets[i + 1] ((M + 1,) int64); twists (M, n_steps, 3) float64\n"
"robot-frame twists [m/s, m/s, rad/s]; keys (n_keys,) int64 ascending step counts ending at\n"
"n_steps; h the step [s]; limits (M, 2) float64 (max speed [m/s], max spin [rad/s]).\n"
"rows (M,) int64: world i's row of the batch's arrays (N rows): tables, a list of N with at\n"
"each member row a float64 array (n_periods, n_keys, a_i, 2) of key points [m]; key_next\n"
"(N,) int64 the period of the table to play, t (N,) float64 the world clocks [s]: a world\n"
"that completes the period has key_next += 1 and t += duration [s]. Out: saved (M, 10) and\n"
"agent_saved (A, 7) float64, the state at the start of the period; status (M, 3) int64\n"
"(code, index, agent): 0 done, 1 key point index of agent not finite, 2 twist of step index\n"
"not finite, 3 robot state after step index not finite (a faulted world stops, nothing of\n"
"it is written back). A world that completed the period has set its row of state (N, 8)\n"
"float64 to (x, y, angle, vx, vy, w) of its base [m, m, rad, m/s, m/s, rad/s] and its\n"
"person's (x, y) [m], of path (N, 4) float64 (path length [m], the (x, y) [m] it was last\n"
"summed at, the person's path length [m]) and the centres of its pedestrians' circles\n"
"(circles (P, 3) float64, world row r's a_i - 1 rows from circle_offsets[r], (N + 1,)\n"
"int64) to its walkers 1.. (x, y). t_physics (N,) float64 (the physics clock [s]) is set\n"
"before every step; counts (N, 3) int64 (collisions, person collisions, touching) is read\n"
"for saved.");

static PyObject *py_advance(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 22) {
        PyErr_SetString(PyExc_TypeError, "advance expects 22 arguments");
        return NULL;
    }
    if (!cp.ready) {
        PyErr_SetString(PyExc_RuntimeError, "advance: init() has not been called");
        return NULL;
    }
    PyObject *walker_list = NULL, *table_list = NULL, *result = NULL;
    Buf handles = {0}, agent_handles = {0}, offsets = {0}, twists = {0}, keys = {0};
    Buf key_next = {0}, clock = {0}, limits = {0}, saved = {0}, agent_saved = {0};
    Buf status = {0}, rows = {0}, state = {0}, path = {0}, t_physics = {0}, counts = {0};
    Buf circles = {0}, circle_offsets = {0};
    Buf *tables = NULL, *walkers = NULL;
    double *scratch = NULL;
    Py_ssize_t m = 0, n_tables = 0, n_walkers = 0;

    if (!PyList_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "walkers: expected a list of arrays");
        return NULL;
    }
    walker_list = args[0];
    m = PyList_GET_SIZE(walker_list);
    double duration, h;
    if (positive_time(args[9], "duration", &duration) < 0 ||
        positive_time(args[10], "h", &h) < 0) {
        return NULL;
    }
    const Py_ssize_t s_handles[2] = {m, 3}, s_any[1] = {-1}, s_m1[1] = {m + 1};
    const Py_ssize_t s_twists[3] = {m, -1, 3}, s_m[1] = {m}, s_m2[2] = {m, 2};
    const Py_ssize_t s_saved[2] = {m, SAVED_ROBOT}, s_status[2] = {m, 3};
    if (buf_get(args[1], &handles, 'u', 0, 2, s_handles, "handles") < 0 ||
        buf_get(args[2], &agent_handles, 'u', 0, 1, s_any, "agent_handles") < 0 ||
        buf_get(args[3], &offsets, 'i', 0, 1, s_m1, "agent_offsets") < 0 ||
        buf_get(args[4], &twists, 'd', 0, 3, s_twists, "twists") < 0 ||
        buf_get(args[5], &keys, 'i', 0, 1, s_any, "keys") < 0 ||
        buf_get(args[11], &limits, 'd', 0, 2, s_m2, "limits") < 0 ||
        buf_get(args[12], &saved, 'd', 1, 2, s_saved, "saved") < 0 ||
        buf_get(args[14], &status, 'i', 1, 2, s_status, "status") < 0 ||
        buf_get(args[15], &rows, 'i', 0, 1, s_m, "rows") < 0) {
        goto done;
    }
    const Py_ssize_t s_state[2] = {-1, STATE_COLUMNS};
    if (buf_get(args[16], &state, 'd', 1, 2, s_state, "state") < 0) {
        goto done;
    }
    const Py_ssize_t n_rows = state.view.shape[0];
    const Py_ssize_t s_path[2] = {n_rows, PATH_COLUMNS}, s_clock[1] = {n_rows};
    const Py_ssize_t s_counts[2] = {n_rows, COUNT_COLUMNS}, s_rows1[1] = {n_rows + 1};
    const Py_ssize_t s_circles[2] = {-1, 3};
    if (buf_get(args[7], &key_next, 'i', 1, 1, s_clock, "key_next") < 0 ||
        buf_get(args[8], &clock, 'd', 1, 1, s_clock, "t") < 0 ||
        buf_get(args[17], &path, 'd', 1, 2, s_path, "path") < 0 ||
        buf_get(args[18], &t_physics, 'd', 1, 1, s_clock, "t_physics") < 0 ||
        buf_get(args[19], &counts, 'i', 0, 2, s_counts, "counts") < 0 ||
        buf_get(args[20], &circles, 'd', 1, 2, s_circles, "circles") < 0 ||
        buf_get(args[21], &circle_offsets, 'i', 0, 1, s_rows1, "circle_offsets") < 0) {
        goto done;
    }
    const int64_t *row = (const int64_t *)rows.view.buf;
    for (Py_ssize_t i = 0; i < m; i++) {
        if (row[i] < 0 || row[i] >= (int64_t)n_rows) {
            PyErr_SetString(PyExc_ValueError, "rows: out of the state array");
            goto done;
        }
    }
    Py_ssize_t n_agents_total = agent_handles.view.shape[0];
    const Py_ssize_t s_agent_saved[2] = {n_agents_total, SAVED_AGENT};
    if (buf_get(args[13], &agent_saved, 'd', 1, 2, s_agent_saved, "agent_saved") < 0) {
        goto done;
    }
    const int64_t *off = (const int64_t *)offsets.view.buf;
    if (check_offsets(off, m, n_agents_total, "agent_offsets") < 0) {
        goto done;
    }
    Py_ssize_t max_agents = 0;
    for (Py_ssize_t i = 0; i < m; i++) {
        if (off[i + 1] - off[i] > max_agents) {
            max_agents = (Py_ssize_t)(off[i + 1] - off[i]);
        }
    }
    const int64_t *co = (const int64_t *)circle_offsets.view.buf;
    if (check_offsets(co, n_rows, circles.view.shape[0], "circle_offsets") < 0) {
        goto done;
    }
    for (Py_ssize_t i = 0; i < m; i++) {
        int64_t n_agents = off[i + 1] - off[i], n_circles = co[row[i] + 1] - co[row[i]];
        if (n_circles != (n_agents > 0 ? n_agents - 1 : 0)) {
            PyErr_SetString(PyExc_ValueError,
                            "circle_offsets: a world has one circle per walker but the first");
            goto done;
        }
    }
    Py_ssize_t n_steps = twists.view.shape[1], n_keys = keys.view.shape[0];
    const int64_t *key = (const int64_t *)keys.view.buf;
    if (n_keys < 1 || key[n_keys - 1] != (int64_t)n_steps) {
        PyErr_SetString(PyExc_ValueError, "keys: must be non-empty and end at n_steps");
        goto done;
    }
    for (Py_ssize_t j = 0; j < n_keys; j++) {
        if (key[j] <= (j ? key[j - 1] : 0)) {
            PyErr_SetString(PyExc_ValueError, "keys: must be positive and increasing");
            goto done;
        }
    }
    const uint64_t *hd = (const uint64_t *)handles.view.buf;
    const uint64_t *ah = (const uint64_t *)agent_handles.view.buf;
    for (Py_ssize_t k = 0; k < 3 * m; k++) {
        if (hd[k] == 0) {
            PyErr_SetString(PyExc_ValueError, "handles: null pointer");
            goto done;
        }
    }
    for (Py_ssize_t k = 0; k < n_agents_total; k++) {
        if (ah[k] == 0) {
            PyErr_SetString(PyExc_ValueError, "agent_handles: null pointer");
            goto done;
        }
    }
    table_list = args[6];
    if (!PyList_Check(table_list) || PyList_GET_SIZE(table_list) != n_rows) {
        PyErr_Format(PyExc_TypeError, "tables: expected a list of %zd (one per row)", n_rows);
        goto done;
    }
    tables = PyMem_Calloc((size_t)(m > 0 ? m : 1), sizeof(Buf));
    walkers = PyMem_Calloc((size_t)(m > 0 ? m : 1), sizeof(Buf));
    scratch = PyMem_Malloc(sizeof(double) * WALKER_COLUMNS *
                           (size_t)(max_agents > 0 ? max_agents : 1));
    if (tables == NULL || walkers == NULL || scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    int64_t *next = (int64_t *)key_next.view.buf;
    double *t = (double *)clock.view.buf;
    for (Py_ssize_t i = 0; i < m; i++) {
        Py_ssize_t n_agents = (Py_ssize_t)(off[i + 1] - off[i]);
        const Py_ssize_t s_table[4] = {-1, n_keys, n_agents, 2};
        if (buf_get(PyList_GET_ITEM(table_list, row[i]), &tables[i], 'd', 0, 4, s_table,
                    "tables[rows[i]]") < 0) {
            goto done;
        }
        n_tables = i + 1;
        if (next[row[i]] < 0 || next[row[i]] >= (int64_t)tables[i].view.shape[0]) {
            PyErr_SetString(PyExc_ValueError, "key_next: out of the table");
            goto done;
        }
        const Py_ssize_t s_walkers[2] = {n_agents, WALKER_COLUMNS};
        if (buf_get(PyList_GET_ITEM(walker_list, i), &walkers[i], 'd', 1, 2, s_walkers,
                    "walkers[i] (one row per agent of agent_offsets)") < 0) {
            goto done;
        }
        n_walkers = i + 1;
    }
    const double *tw = (const double *)twists.view.buf;
    const double *lim = (const double *)limits.view.buf;
    double *sv = (double *)saved.view.buf, *asv = (double *)agent_saved.view.buf;
    int64_t *st = (int64_t *)status.view.buf;
    for (Py_ssize_t i = 0; i < m; i++) {
        Py_ssize_t n_agents = (Py_ssize_t)(off[i + 1] - off[i]);
        void *agent_bodies[64], **bodies = agent_bodies;
        if (n_agents > 64) {
            bodies = PyMem_Malloc(sizeof(void *) * (size_t)n_agents);
            if (bodies == NULL) {
                PyErr_NoMemory();
                goto done;
            }
        }
        for (Py_ssize_t a = 0; a < n_agents; a++) {
            bodies[a] = (void *)(uintptr_t)ah[off[i] + a];
        }
        Py_ssize_t r = (Py_ssize_t)row[i];
        const double *points =
            (const double *)tables[i].view.buf + (Py_ssize_t)next[r] * n_keys * n_agents * 2;
        double t0 = t[r];
        run_world((double *)walkers[i].view.buf, (double *)path.view.buf + PATH_COLUMNS * r,
                  (double *)t_physics.view.buf + r,
                  (const int64_t *)counts.view.buf + COUNT_COLUMNS * r,
                  (void *)(uintptr_t)hd[3 * i], (void *)(uintptr_t)hd[3 * i + 1],
                  (void *)(uintptr_t)hd[3 * i + 2], bodies, n_agents, tw + 3 * n_steps * i, key,
                  n_keys, points, t0, h, lim[2 * i], lim[2 * i + 1], sv + SAVED_ROBOT * i,
                  asv + SAVED_AGENT * off[i], scratch, st + 3 * i,
                  (double *)state.view.buf + STATE_COLUMNS * r,
                  (double *)circles.view.buf + 3 * co[r]);
        if (bodies != agent_bodies) {
            PyMem_Free(bodies);
        }
        if (PyErr_Occurred()) { /* raised by a contact callback inside cpSpaceStep */
            goto done;
        }
        if (st[3 * i] == OK) { /* the world's clock and key table move on */
            t[r] = t0 + duration;
            next[r] += 1;
        }
    }
    result = Py_NewRef(Py_None);
done:
    for (Py_ssize_t i = 0; i < n_tables; i++) {
        buf_release(&tables[i]);
    }
    for (Py_ssize_t i = 0; i < n_walkers; i++) {
        buf_release(&walkers[i]);
    }
    PyMem_Free(tables);
    PyMem_Free(walkers);
    PyMem_Free(scratch);
    buf_release(&handles);
    buf_release(&agent_handles);
    buf_release(&offsets);
    buf_release(&twists);
    buf_release(&keys);
    buf_release(&key_next);
    buf_release(&clock);
    buf_release(&limits);
    buf_release(&saved);
    buf_release(&agent_saved);
    buf_release(&status);
    buf_release(&rows);
    buf_release(&state);
    buf_release(&path);
    buf_release(&t_physics);
    buf_release(&counts);
    buf_release(&circles);
    buf_release(&circle_offsets);
    return result;
}

/* ------------------------------------------------------------------------- ORCA crowds */

/* The ORCA step of the crowds of a batch (follow_env.world.crowd.walk_crowds, whose Python
 * loop of pyrvo calls is the reference): RVO2 is called directly, through the addresses of
 * the functions of the RVO2 library that pyrvo ships (libRVO), handed over once by
 * init_crowd(); the simulators are the RVO::RVOSimulator objects that the pyrvo objects hold.
 * RVO2's Vector2 is struct {float x, y;} passed by reference; a member function is called as
 * a function whose first argument is the object (the Itanium C++ ABI of these platforms).
 * The same library does the same float arithmetic on the same inputs, so the walk is
 * bit-identical to the reference (tests/test_crowd.py). */

typedef struct {
    float x, y;
} rvoVector2;

typedef void (*RvoStepFn)(void *);
typedef void (*RvoSetVectorFn)(void *, size_t, const rvoVector2 *);
typedef const rvoVector2 *(*RvoGetVectorFn)(const void *, size_t);

static struct {
    RvoStepFn do_step;
    RvoSetVectorFn set_position;
    RvoSetVectorFn set_velocity;
    RvoSetVectorFn set_pref_velocity;
    RvoGetVectorFn get_position;
    PyTypeObject *type; /* pyrvo.RVOSimulator (a strong reference) */
    int ready;
} rvo;

#define N_RVO_FUNCTIONS 5
static const char *const rvo_function_names[N_RVO_FUNCTIONS] = {
    "_ZN3RVO12RVOSimulator6doStepEv",                            /* doStep() */
    "_ZN3RVO12RVOSimulator16setAgentPositionEmRKNS_7Vector2E",     /* setAgentPosition */
    "_ZN3RVO12RVOSimulator16setAgentVelocityEmRKNS_7Vector2E",     /* setAgentVelocity */
    "_ZN3RVO12RVOSimulator20setAgentPrefVelocityEmRKNS_7Vector2E", /* setAgentPrefVelocity */
    "_ZNK3RVO12RVOSimulator16getAgentPositionEm",                /* getAgentPosition */
};

/* The RVO::RVOSimulator of a pyrvo.RVOSimulator: a pybind11 instance of simple layout keeps
 * the pointer to its C++ value first after the object header. */
static void *rvo_simulator(PyObject *sim)
{
    if (Py_TYPE(sim) != rvo.type) {
        PyErr_Format(PyExc_TypeError, "expected a pyrvo.RVOSimulator, got %.100s",
                     Py_TYPE(sim)->tp_name);
        return NULL;
    }
    void *value = *(void **)((char *)sim + sizeof(PyObject));
    if (value == NULL) {
        PyErr_SetString(PyExc_ValueError, "pyrvo.RVOSimulator not initialised");
    }
    return value;
}

PyDoc_STRVAR(init_crowd_doc,
"init_crowd(simulator_type, addresses) -> None\n\n"
"pyrvo.RVOSimulator and the addresses (ints) of the RVO2 functions named in RVO_FUNCTIONS,\n"
"in that order, taken from the library pyrvo loads; walk_crowds raises RuntimeError until\n"
"this was called.");

static PyObject *py_init_crowd(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 2 || !PyType_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "init_crowd expects (simulator_type, addresses)");
        return NULL;
    }
    void *address[N_RVO_FUNCTIONS];
    if (read_addresses(args[1], address, rvo_function_names, N_RVO_FUNCTIONS, "init_crowd") < 0) {
        return NULL;
    }
    rvo.do_step = (RvoStepFn)address[0];
    rvo.set_position = (RvoSetVectorFn)address[1];
    rvo.set_velocity = (RvoSetVectorFn)address[2];
    rvo.set_pref_velocity = (RvoSetVectorFn)address[3];
    rvo.get_position = (RvoGetVectorFn)address[4];
    Py_INCREF(args[0]);
    Py_XDECREF((PyObject *)rvo.type);
    rvo.type = (PyTypeObject *)args[0];
    rvo.ready = 1;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(agent_position_doc,
"agent_position(simulator, agent) -> (x, y)\n\n"
"RVOSimulator::getAgentPosition of one agent of a pyrvo.RVOSimulator, read through the\n"
"compiled path (follow_env.world.physics checks it against pyrvo's own answer at import).");

static PyObject *py_agent_position(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "agent_position expects (simulator, agent)");
        return NULL;
    }
    if (!rvo.ready) {
        PyErr_SetString(PyExc_RuntimeError, "agent_position: init_crowd() has not been called");
        return NULL;
    }
    void *sim = rvo_simulator(args[0]);
    if (sim == NULL) {
        return NULL;
    }
    size_t agent = PyLong_AsSize_t(args[1]);
    if (agent == (size_t)-1 && PyErr_Occurred()) {
        return NULL;
    }
    const rvoVector2 *p = rvo.get_position(sim, agent);
    return Py_BuildValue("(dd)", (double)p->x, (double)p->y);
}

static rvoVector2 vector2(double x, double y)
{
    rvoVector2 v = {(float)x, (float)y}; /* pybind11's float cast: round to nearest */
    return v;
}

PyDoc_STRVAR(walk_crowds_doc,
"walk_crowds(simulators, agents, robots, goals, dt, pedestrians, bounds, preferred,\n"
"            person_out, out[, tables, key]) -> None\n\n"
"One key interval of M crowds: per crowd c (simulators[c], a pyrvo.RVOSimulator whose time\n"
"step is dt already) the robot agent agents[c, 0] (-1: none) set to robots[c] = (x, y, vx,\n"
"vy) unless robots is None, the person agent agents[c, 1] aimed at goals[c] (given way to\n"
"the crowd when agents[c, 2] is 1), each pedestrian agent pedestrians[bounds[c]:bounds[c+1]]\n"
"given its preferred velocity, one RVO2 step; person_out[c] is the person's point after it\n"
"and out the pedestrians' positions. agents (M, 3) int64, robots (M, 4), goals (M, 2),\n"
"pedestrians (P,) int64, bounds (M + 1,) int64, preferred (P, 2), person_out (M, 2) and out\n"
"(P, 2) float64; the agent numbers must be those the simulators gave.\n"
"With tables, a list of M C-contiguous float64 arrays (k, 1 + m_c, 2) (m_c = bounds[c + 1]\n"
"- bounds[c]: per crowd its key points, the person's then its pedestrians'), and key (an int,\n"
"0 <= key < k), goals and person_out are None: crowd c's person is aimed at tables[c][key,\n"
"0] and the person's and the pedestrians' points after the step are written to\n"
"tables[c][key] (the pedestrians' to out as well).");

static PyObject *py_walk_crowds(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 10 && nargs != 12) {
        PyErr_SetString(PyExc_TypeError,
                        "walk_crowds expects 10 arguments, or 12 with tables and key");
        return NULL;
    }
    if (!rvo.ready) {
        PyErr_SetString(PyExc_RuntimeError, "walk_crowds: init_crowd() has not been called");
        return NULL;
    }
    if (!PyList_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "simulators: expected a list of pyrvo.RVOSimulator");
        return NULL;
    }
    PyObject *sims = args[0], *result = NULL;
    Py_ssize_t m = PyList_GET_SIZE(sims);
    int with_tables = nargs == 12;
    Py_ssize_t key = 0;
    if (with_tables) {
        if (!PyList_Check(args[10]) || PyList_GET_SIZE(args[10]) != m) {
            PyErr_SetString(PyExc_TypeError, "tables: expected a list of one array per crowd");
            return NULL;
        }
        if (args[3] != Py_None || args[8] != Py_None) {
            PyErr_SetString(PyExc_TypeError, "goals, person_out: must be None with tables");
            return NULL;
        }
        key = PyLong_AsSsize_t(args[11]);
        if (key == -1 && PyErr_Occurred()) {
            return NULL;
        }
    }
    double dt;
    if (positive_time(args[4], "dt", &dt) < 0) {
        return NULL;
    }
    int set_robots = args[2] != Py_None;
    Buf agents = {0}, robots = {0}, goals = {0}, pedestrians = {0}, bounds = {0};
    Buf preferred = {0}, person_out = {0}, out = {0};
    Buf *tables = NULL;
    Py_ssize_t n_tables = 0;
    const Py_ssize_t s_agents[2] = {m, 3}, s_robots[2] = {m, 4}, s_m2[2] = {m, 2};
    const Py_ssize_t s_any[1] = {-1}, s_m1[1] = {m + 1};
    if (buf_get(args[1], &agents, 'i', 0, 2, s_agents, "agents") < 0 ||
        (set_robots && buf_get(args[2], &robots, 'd', 0, 2, s_robots, "robots") < 0) ||
        (!with_tables && buf_get(args[3], &goals, 'd', 0, 2, s_m2, "goals") < 0) ||
        buf_get(args[5], &pedestrians, 'i', 0, 1, s_any, "pedestrians") < 0 ||
        buf_get(args[6], &bounds, 'i', 0, 1, s_m1, "bounds") < 0) {
        goto done;
    }
    Py_ssize_t p = pedestrians.view.shape[0];
    const Py_ssize_t s_p2[2] = {p, 2};
    if (buf_get(args[7], &preferred, 'd', 0, 2, s_p2, "preferred") < 0 ||
        (!with_tables && buf_get(args[8], &person_out, 'd', 1, 2, s_m2, "person_out") < 0) ||
        buf_get(args[9], &out, 'd', 1, 2, s_p2, "out") < 0) {
        goto done;
    }
    const int64_t *agent = agents.view.buf, *ids = pedestrians.view.buf;
    const int64_t *bound = bounds.view.buf;
    if (bound[0] != 0 || bound[m] != p) {
        PyErr_SetString(PyExc_ValueError, "bounds: must run from 0 to len(pedestrians)");
        goto done;
    }
    for (Py_ssize_t c = 0; c < m; c++) {
        if (bound[c + 1] < bound[c] || agent[3 * c + 1] < 0 || agent[3 * c + 0] < -1) {
            PyErr_Format(PyExc_ValueError, "crowd %zd: bad bounds or agent numbers", c);
            goto done;
        }
    }
    for (Py_ssize_t k = 0; k < p; k++) {
        if (ids[k] < 0) {
            PyErr_Format(PyExc_ValueError, "pedestrians[%zd]: negative agent number", k);
            goto done;
        }
    }
    if (with_tables) {
        tables = PyMem_Calloc((size_t)(m > 0 ? m : 1), sizeof(Buf));
        if (tables == NULL) {
            PyErr_NoMemory();
            goto done;
        }
        for (Py_ssize_t c = 0; c < m; c++) {
            const Py_ssize_t s_table[3] = {-1, 1 + (Py_ssize_t)(bound[c + 1] - bound[c]), 2};
            if (buf_get(PyList_GET_ITEM(args[10], c), &tables[c], 'd', 1, 3, s_table,
                        "tables[c] (k, 1 + its pedestrians, 2)") < 0) {
                goto done;
            }
            n_tables = c + 1;
            if (key < 0 || key >= tables[c].view.shape[0]) {
                PyErr_SetString(PyExc_ValueError, "key: out of a crowd's table");
                goto done;
            }
        }
    }
    const double *robot = robots.view.buf, *goal = goals.view.buf;
    const double *pref = preferred.view.buf;
    double *person = person_out.view.buf, *where = out.view.buf;
    for (Py_ssize_t c = 0; c < m; c++) {
        void *sim = rvo_simulator(PyList_GET_ITEM(sims, c));
        if (sim == NULL) {
            goto done;
        }
        const int64_t *a = agent + 3 * c;
        /* with tables: this crowd's points of the key, the person's first */
        double *points = with_tables ? (double *)tables[c].view.buf +
                                           key * 2 * (1 + (bound[c + 1] - bound[c]))
                                     : NULL;
        if (set_robots && a[0] >= 0) {
            const double *r = robot + 4 * c;
            rvoVector2 position = vector2(r[0], r[1]), velocity = vector2(r[2], r[3]);
            rvo.set_position(sim, (size_t)a[0], &position);
            rvo.set_velocity(sim, (size_t)a[0], &velocity);
            rvo.set_pref_velocity(sim, (size_t)a[0], &velocity);
        }
        const rvoVector2 *now = rvo.get_position(sim, (size_t)a[1]);
        double gx = with_tables ? points[0] : goal[2 * c];
        double gy = with_tables ? points[1] : goal[2 * c + 1];
        rvoVector2 aim = vector2((gx - (double)now->x) / dt, (gy - (double)now->y) / dt);
        if (!a[2]) {
            rvo.set_velocity(sim, (size_t)a[1], &aim);
        }
        rvo.set_pref_velocity(sim, (size_t)a[1], &aim);
        for (int64_t k = bound[c]; k < bound[c + 1]; k++) {
            rvoVector2 v = vector2(pref[2 * k], pref[2 * k + 1]);
            rvo.set_pref_velocity(sim, (size_t)ids[k], &v);
        }
        rvo.do_step(sim);
        if (a[2]) {
            const rvoVector2 *moved = rvo.get_position(sim, (size_t)a[1]);
            gx = (double)moved->x;
            gy = (double)moved->y;
        } else {
            rvoVector2 at = vector2(gx, gy);
            rvo.set_position(sim, (size_t)a[1], &at);
        }
        if (with_tables) {
            points[0] = gx;
            points[1] = gy;
        } else {
            person[2 * c] = gx;
            person[2 * c + 1] = gy;
        }
        for (int64_t k = bound[c]; k < bound[c + 1]; k++) {
            const rvoVector2 *q = rvo.get_position(sim, (size_t)ids[k]);
            where[2 * k] = (double)q->x;
            where[2 * k + 1] = (double)q->y;
        }
        if (with_tables) {
            memcpy(points + 2, where + 2 * bound[c],
                   sizeof(double) * 2 * (size_t)(bound[c + 1] - bound[c]));
        }
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    for (Py_ssize_t c = 0; c < n_tables; c++) {
        buf_release(&tables[c]);
    }
    PyMem_Free(tables);
    buf_release(&agents);
    buf_release(&robots);
    buf_release(&goals);
    buf_release(&pedestrians);
    buf_release(&bounds);
    buf_release(&preferred);
    buf_release(&person_out);
    buf_release(&out);
    return result;
}

/* ------------------------------------------------------------------ pending pymunk work */

/* The attributes of a pymunk.Space that follow_env.world.world._pending reads: True if any is
 * true (bodies to check, additions, removals or post-step callbacks queued, shapes removed
 * since the last step, a threaded space). */
#define N_PENDING 6
static const char *const pending_names[N_PENDING] = {
    "_bodies_to_check", "_add_later", "_remove_later", "_post_step_callbacks",
    "_removed_shapes", "threaded",
};
static PyObject *pending_attributes[N_PENDING];

PyDoc_STRVAR(pending_rows_doc,
"pending_rows(spaces, rows) -> list\n\n"
"The rows i of rows (a list of int) whose pymunk.Space spaces[i] has pending work, i.e. for\n"
"which Space.step would do more than cpSpaceStep (follow_env.world.world._pending, the\n"
"reference, for each).");

static PyObject *py_pending_rows(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 2 || !PyList_Check(args[0]) || !PyList_Check(args[1])) {
        PyErr_SetString(PyExc_TypeError, "pending_rows expects (spaces: list, rows: list)");
        return NULL;
    }
    PyObject *spaces = args[0], *rows = args[1];
    PyObject *out = PyList_New(0);
    if (out == NULL) {
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(spaces);
    for (Py_ssize_t k = 0; k < PyList_GET_SIZE(rows); k++) {
        PyObject *item = PyList_GET_ITEM(rows, k);
        Py_ssize_t i = PyLong_AsSsize_t(item);
        if (i == -1 && PyErr_Occurred()) {
            goto fail;
        }
        if (i < 0 || i >= n) {
            PyErr_SetString(PyExc_IndexError, "pending_rows: a row out of spaces");
            goto fail;
        }
        PyObject *space = PyList_GET_ITEM(spaces, i);
        for (int a = 0; a < N_PENDING; a++) {
            PyObject *value = PyObject_GetAttr(space, pending_attributes[a]);
            if (value == NULL) {
                goto fail;
            }
            int truth = PyObject_IsTrue(value);
            Py_DECREF(value);
            if (truth < 0) {
                goto fail;
            }
            if (truth) {
                if (PyList_Append(out, item) < 0) {
                    goto fail;
                }
                break;
            }
        }
    }
    return out;
fail:
    Py_DECREF(out);
    return NULL;
}

/* ----------------------------------------------------------------------- module */

static PyMethodDef methods[] = {
    {"init", (PyCFunction)py_init, METH_O, init_doc},
    {"advance", (PyCFunction)(void (*)(void))py_advance, METH_FASTCALL, advance_doc},
    {"init_crowd", (PyCFunction)(void (*)(void))py_init_crowd, METH_FASTCALL, init_crowd_doc},
    {"agent_position", (PyCFunction)(void (*)(void))py_agent_position, METH_FASTCALL,
     agent_position_doc},
    {"walk_crowds", (PyCFunction)(void (*)(void))py_walk_crowds, METH_FASTCALL,
     walk_crowds_doc},
    {"pending_rows", (PyCFunction)(void (*)(void))py_pending_rows, METH_FASTCALL,
     pending_rows_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    "follow_env.world.physics_native",
    "Compiled period loop of follow_env.world (see follow_env.world.physics; the Python loop "
    "World._advance is the reference).",
    -1,
    methods,
    NULL,
    NULL,
    NULL,
    NULL,
};

/* mod.attribute = the tuple of the n strings names. */
static int add_names(PyObject *mod, const char *attribute, const char *const *names, int n)
{
    PyObject *tuple = PyTuple_New(n);
    if (tuple == NULL) {
        return -1;
    }
    for (int k = 0; k < n; k++) {
        PyObject *name = PyUnicode_FromString(names[k]);
        if (name == NULL) {
            Py_DECREF(tuple);
            return -1;
        }
        PyTuple_SET_ITEM(tuple, k, name);
    }
    if (PyModule_AddObject(mod, attribute, tuple) < 0) {
        Py_DECREF(tuple);
        return -1;
    }
    return 0;
}

PyMODINIT_FUNC PyInit_physics_native(void)
{
    PyObject *mod = PyModule_Create(&module);
    if (mod == NULL) {
        return NULL;
    }
    if (add_names(mod, "FUNCTIONS", function_names, N_FUNCTIONS) < 0 ||
        add_names(mod, "RVO_FUNCTIONS", rvo_function_names, N_RVO_FUNCTIONS) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    for (int a = 0; a < N_PENDING; a++) {
        if (pending_attributes[a] == NULL &&
            (pending_attributes[a] = PyUnicode_InternFromString(pending_names[a])) == NULL) {
            Py_DECREF(mod);
            return NULL;
        }
    }
    if (PyModule_AddIntConstant(mod, "ABI", ABI) < 0 ||
        PyModule_AddIntConstant(mod, "SAVED_ROBOT", SAVED_ROBOT) < 0 ||
        PyModule_AddIntConstant(mod, "SAVED_AGENT", SAVED_AGENT) < 0 ||
        PyModule_AddIntConstant(mod, "STATE_COLUMNS", STATE_COLUMNS) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
