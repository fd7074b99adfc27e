/* The random draws of one sensor tick for every robot of a batch, in one call
 * (follow_env.sensors.noise_native; follow_env/sensors/common.py ``draw_noise`` is the
 * reference and the caller).
 *
 * Robot i draws ``normals.shape[1]`` standard normal and then ``uniforms.shape[1]`` uniform
 * [0, 1) numbers from its own numpy Generator ``rngs[i]``, into row i of the two arrays. The
 * fills are numpy's own (``random_standard_normal_fill`` and ``random_standard_uniform_fill``
 * of numpy's static ``npyrandom`` library, the functions ``Generator.standard_normal(out=)``
 * and ``Generator.random(out=)`` call), on the generator's own ``bitgen_t`` (its bit
 * generator's ``capsule``), so the numbers and the generator's state afterwards are
 * bit-identical to the two method calls.
 *
 * Like the methods, a draw holds the bit generator's ``lock``. It is taken without waiting
 * (waiting with the interpreter lock held could deadlock with a thread that fills outside
 * it): if a generator is busy, the call stops before that robot and returns how many rows
 * it drew, and the caller draws the rest through the methods.
 *
 * Plain CPython C API; built by setup.py against numpy's headers and npyrandom.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#include "numpy/random/distributions.h"

#include "../native_buffers.h"

#define NOISE_ABI 1

static PyObject *str_bit_generator, *str_capsule, *str_lock, *str_acquire, *str_release;

/* A writable C-contiguous float64 matrix argument. */
static int get_matrix(PyObject *obj, const char *name, Py_buffer *view, int *held)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
        if (conversion_error()) {
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError,
                         "draw: %s must be a writable C-contiguous float64 (N, k) array", name);
        }
        return -1;
    }
    *held = 1;
    if (format_char(view->format) != 'd' || view->ndim != 2) {
        PyErr_Format(PyExc_TypeError, "draw: %s must be a float64 (N, k) array", name);
        return -1;
    }
    return 0;
}

/* Fill ``count`` normals and ``count_u`` uniforms from ``rng`` under its lock.
 * Returns 1 when drawn, 0 when the lock is busy, -1 on error. */
static int draw_one(PyObject *rng, double *normals, Py_ssize_t count, double *uniforms,
                    Py_ssize_t count_u)
{
    int result = -1;
    PyObject *bit_generator = NULL, *capsule = NULL, *lock = NULL, *got = NULL;
    bit_generator = PyObject_GetAttr(rng, str_bit_generator);
    if (bit_generator == NULL) {
        goto done;
    }
    capsule = PyObject_GetAttr(bit_generator, str_capsule);
    if (capsule == NULL) {
        goto done;
    }
    bitgen_t *bitgen = (bitgen_t *)PyCapsule_GetPointer(capsule, "BitGenerator");
    if (bitgen == NULL) {
        goto done;
    }
    lock = PyObject_GetAttr(bit_generator, str_lock);
    if (lock == NULL) {
        goto done;
    }
    got = PyObject_CallMethodOneArg(lock, str_acquire, Py_False);
    if (got == NULL) {
        goto done;
    }
    if (got != Py_True) {
        result = 0;
        goto done;
    }
    random_standard_normal_fill(bitgen, count, normals);
    random_standard_uniform_fill(bitgen, count_u, uniforms);
    PyObject *released = PyObject_CallMethodNoArgs(lock, str_release);
    if (released == NULL) {
        goto done;
    }
    Py_DECREF(released);
    result = 1;
done:
    Py_XDECREF(got);
    Py_XDECREF(lock);
    Py_XDECREF(capsule);
    Py_XDECREF(bit_generator);
    return result;
}

PyDoc_STRVAR(draw_doc,
"draw(rngs, rows, normals, uniforms) -> int\n\n"
"For each row i of ``rows`` in order (a sequence of ints; None = every row), fill\n"
"``normals[i]`` with standard normal and then ``uniforms[i]`` with uniform [0, 1) numbers\n"
"from the numpy Generator ``rngs[i]``, as ``standard_normal(out=)`` and ``random(out=)``.\n"
"``normals`` (N, a) and ``uniforms`` (N, b) are writable C-contiguous float64 arrays.\n"
"Returns how many rows of ``rows`` were drawn: fewer than all when a generator's lock was\n"
"busy (the caller draws the rest).");

static PyObject *draw(PyObject *self, PyObject *args)
{
    PyObject *rngs_arg, *rows_arg, *normals_arg, *uniforms_arg;
    if (!PyArg_ParseTuple(args, "OOOO:draw", &rngs_arg, &rows_arg, &normals_arg, &uniforms_arg)) {
        return NULL;
    }
    PyObject *result = NULL, *rngs = NULL, *rows = NULL;
    Py_buffer normals, uniforms;
    int normals_held = 0, uniforms_held = 0;
    rngs = PySequence_Fast(rngs_arg, "draw: rngs must be a sequence of numpy Generators");
    if (rngs == NULL) {
        goto done;
    }
    if (rows_arg != Py_None) {
        rows = PySequence_Fast(rows_arg, "draw: rows must be a sequence of ints or None");
        if (rows == NULL) {
            goto done;
        }
    }
    if (get_matrix(normals_arg, "normals", &normals, &normals_held) < 0 ||
        get_matrix(uniforms_arg, "uniforms", &uniforms, &uniforms_held) < 0) {
        goto done;
    }
    Py_ssize_t n = PySequence_Fast_GET_SIZE(rngs);
    if (normals.shape[0] != n || uniforms.shape[0] != n) {
        PyErr_Format(PyExc_ValueError,
                     "draw: normals and uniforms must have one row per generator (%zd), got "
                     "%zd and %zd", n, normals.shape[0], uniforms.shape[0]);
        goto done;
    }
    Py_ssize_t a = normals.shape[1], b = uniforms.shape[1];
    Py_ssize_t count = rows == NULL ? n : PySequence_Fast_GET_SIZE(rows);
    Py_ssize_t drawn = 0;
    for (; drawn < count; drawn++) {
        Py_ssize_t i = drawn;
        if (rows != NULL) {
            i = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(rows, drawn));
            if (i == -1 && PyErr_Occurred()) {
                goto done;
            }
            if (i < 0 || i >= n) {
                PyErr_Format(PyExc_IndexError, "draw: row %zd is out of range [0, %zd)", i, n);
                goto done;
            }
        }
        int status = draw_one(PySequence_Fast_GET_ITEM(rngs, i), (double *)normals.buf + i * a,
                              a, (double *)uniforms.buf + i * b, b);
        if (status < 0) {
            goto done;
        }
        if (status == 0) {
            break;
        }
    }
    result = PyLong_FromSsize_t(drawn);
done:
    view_release(&normals, &normals_held);
    view_release(&uniforms, &uniforms_held);
    Py_XDECREF(rows);
    Py_XDECREF(rngs);
    return result;
}

static PyMethodDef methods[] = {
    {"draw", draw, METH_VARARGS, draw_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "noise_native",
    "The random draws of one sensor tick for every robot of a batch (numpy's own fills).", -1,
    methods,
};

PyMODINIT_FUNC PyInit_noise_native(void)
{
    str_bit_generator = PyUnicode_InternFromString("bit_generator");
    str_capsule = PyUnicode_InternFromString("capsule");
    str_lock = PyUnicode_InternFromString("lock");
    str_acquire = PyUnicode_InternFromString("acquire");
    str_release = PyUnicode_InternFromString("release");
    if (!str_bit_generator || !str_capsule || !str_lock || !str_acquire || !str_release) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    if (PyModule_AddIntConstant(m, "ABI", NOISE_ABI) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
