/* Buffer-protocol helpers shared by the compiled kernels of follow_env (geometry_native.c,
 * world/physics_native.c, sensors/noise_native.c, controller/obstacle_native.c and
 * controller/motion_native.c): reading a buffer's element format, releasing a held view and
 * checking an offsets array. Each kernel checks its own dtypes and shapes with them.
 *
 * Plain CPython C API; include after <Python.h>.
 */

#ifndef FOLLOW_ENV_NATIVE_BUFFERS_H
#define FOLLOW_ENV_NATIVE_BUFFERS_H

#include <stdint.h>

/* The format character of a native-size, native-order buffer format ("d", "l", "=q", ...):
 * 'B' for no format (unsigned bytes), '\0' for a foreign byte order or a format of more than
 * one character. */
static inline char format_char(const char *fmt)
{
    if (fmt == NULL) {
        return 'B';
    }
    if (*fmt == '@' || *fmt == '=') {
        fmt++;
    }
    else if (*fmt == '<' || *fmt == '>') {
        const uint16_t one = 1;
        const int little = *(const unsigned char *)&one == 1;
        if ((*fmt == '<') != little) {
            return '\0';
        }
        fmt++;
    }
    return fmt[0] != '\0' && fmt[1] == '\0' ? fmt[0] : '\0';
}

/* True if the pending error says only that an object is not the buffer asked for (not a
 * buffer, not C-contiguous, read-only): the caller may replace it with its own TypeError.
 * False for anything else (MemoryError, KeyboardInterrupt, ...), which must be kept. */
static inline int conversion_error(void)
{
    return PyErr_ExceptionMatches(PyExc_TypeError) || PyErr_ExceptionMatches(PyExc_BufferError) ||
           PyErr_ExceptionMatches(PyExc_ValueError);
}

/* Release ``view`` if ``*held`` and clear ``*held`` (safe to call twice). */
static inline void view_release(Py_buffer *view, int *held)
{
    if (*held) {
        PyBuffer_Release(view);
        *held = 0;
    }
}

/* Offsets (n + 1,) that start at 0, never decrease and end at total; ValueError otherwise. */
static inline int check_offsets(const int64_t *off, Py_ssize_t n, Py_ssize_t total,
                                const char *name)
{
    if (off[0] != 0 || off[n] != (int64_t)total) {
        PyErr_Format(PyExc_ValueError, "%s: must start at 0 and end at %zd", name, total);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        if (off[i + 1] < off[i]) {
            PyErr_Format(PyExc_ValueError, "%s: must not decrease", name);
            return -1;
        }
    }
    return 0;
}

#endif /* FOLLOW_ENV_NATIVE_BUFFERS_H */
