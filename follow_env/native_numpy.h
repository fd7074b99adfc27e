/* numpy's float64 rules that the compiled kernels mirror (geometry_native.c,
 * controller/obstacle_native.c, controller/motion_native.c), so that their numbers are the
 * numpy reference's bit for bit.
 *
 * np.maximum(a, b) / np.minimum(a, b): a NaN operand propagates (the first one when both
 * are NaN); of two equal values the second, which decides the sign of a zero
 * (np.maximum(-0.0, 0.0) is 0.0, np.minimum(0.0, -0.0) is -0.0). np.minimum is also one
 * step of np.minimum.at.
 */

#ifndef FOLLOW_ENV_NATIVE_NUMPY_H
#define FOLLOW_ENV_NATIVE_NUMPY_H

static inline double np_maximum(double a, double b)
{
    if (a != a) {
        return a;
    }
    if (b != b) {
        return b;
    }
    return a > b ? a : b;
}

static inline double np_minimum(double a, double b)
{
    if (a != a) {
        return a;
    }
    if (b != b) {
        return b;
    }
    return a < b ? a : b;
}

#endif /* FOLLOW_ENV_NATIVE_NUMPY_H */
