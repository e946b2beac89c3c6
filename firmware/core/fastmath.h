/*
 * fastmath.h - the few transcendental functions the control step needs, as
 * short polynomials: the step's cost bar (2,000 instructions on the M4) does
 * not leave room for newlib's atan2f (~120) and cosf (~80) four times a step.
 *
 * fm_atan2f: |error| <= 2e-6 rad, 0.0001 deg (odd minimax polynomial of degree 13 on [0, 1]).
 * fm_cosf_small: |x| <= pi/2, |error| <= 2e-6 (Taylor to x^10).
 * Both are checked against libm in firmware/tests/test_core.c.
 */
#ifndef PIVOT_FASTMATH_H
#define PIVOT_FASTMATH_H

#include <math.h>
#include <stdbool.h>

#define FM_PI 3.14159265358979f
#define FM_PI_2 1.57079632679490f

/* fminf / fmaxf for operands that are never NaN: two instructions, where
 * -Os on the M4 (no VMINNM) calls newlib. */
static inline float fm_minf(float a, float b)
{
    return b < a ? b : a;
}

static inline float fm_maxf(float a, float b)
{
    return b > a ? b : a;
}

static inline __attribute__((always_inline)) float fm_atan2f(float y, float x)
{
    const float ax = fabsf(x);
    const float ay = fabsf(y);
    if (!(ax > 0.0f) && !(ay > 0.0f)) {
        return (isnan(x) || isnan(y)) ? NAN : 0.0f;
    }
    const bool swap = ay > ax;
    const float t = swap ? ax / ay : ay / ax; /* in [0, 1] */
    const float z = t * t;
    float p = 0.006810836f;
    p = p * z - 0.033601914f;
    p = p * z + 0.079621874f;
    p = p * z - 0.132333055f;
    p = p * z + 0.198078275f;
    p = p * z - 0.333173722f;
    p = p * z + 0.999996126f;
    float a = t * p;
    if (swap) {
        a = FM_PI_2 - a;
    }
    if (x < 0.0f) {
        a = FM_PI - a;
    }
    return (y < 0.0f) ? -a : a;
}

static inline float fm_cosf_small(float x)
{
    const float z = x * x;
    float p = -1.0f / 3628800.0f;
    p = p * z + 1.0f / 40320.0f;
    p = p * z - 1.0f / 720.0f;
    p = p * z + 1.0f / 24.0f;
    p = p * z - 0.5f;
    return p * z + 1.0f;
}

#endif
