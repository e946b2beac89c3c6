/*
 * arc.h - the 270 degree arc: direct or reversed wheel, with hysteresis.
 *
 * A wheel asked to move in body-frame direction phi can point there directly
 * (alpha = phi, |phi| <= lim) or reversed (alpha = phi -/+ pi, drive negated,
 * |phi| >= pi - lim). Where both reach, the wheel keeps its current choice;
 * it switches only when the choice leaves its reach.
 */
#ifndef PIVOT_ARC_H
#define PIVOT_ARC_H

#include <math.h>
#include <stdbool.h>
#include <stdint.h>

#include "geometry.h"

typedef struct {
    bool chosen;   /* a choice has been made since reset */
    bool reversed; /* current choice */
} arc_choice_t;

typedef struct {
    float angle_rad;  /* pivot setpoint, within [-lim, lim] */
    float speed_frac; /* signed rolling speed */
} module_state_t;

/* Wrap an angle into (-pi, pi]. */
float arc_wrap(float a_rad);

/* Pick direct or reversed for direction phi_rad at speed_frac >= 0.
 * current_rad breaks the tie on the first choice (closest wins).
 * Cannot fail; lim_rad must be in [pi/2, 3pi/4]. */
module_state_t arc_select(arc_choice_t *c, float phi_rad, float speed_frac,
                          float current_rad, float lim_rad);

/* arc_select inlined for the control step (the same rule; arc_select is it). */
static inline __attribute__((always_inline)) module_state_t
arc_select_inline(arc_choice_t *c, float phi_rad, float speed_frac, float current_rad,
                  float lim_rad)
{
    /* (-pi, pi] already: the common case (atan2 results), no call */
    const float phi = (phi_rad > -PIVOT_PI && phi_rad <= PIVOT_PI) ? phi_rad : arc_wrap(phi_rad);
    const float rev = (phi > 0.0f) ? phi - PIVOT_PI : phi + PIVOT_PI;
    const bool direct_ok = fabsf(phi) <= lim_rad;
    const bool rev_ok = fabsf(rev) <= lim_rad;
    bool reversed;
    if (direct_ok && rev_ok) {
        if (c->chosen) {
            reversed = c->reversed;
        } else {
            reversed = fabsf(rev - current_rad) < fabsf(phi - current_rad);
        }
    } else {
        reversed = !direct_ok;
    }
    c->chosen = true;
    c->reversed = reversed;
    module_state_t m;
    m.angle_rad = reversed ? rev : phi;
    m.speed_frac = reversed ? -speed_frac : speed_frac;
    return m;
}

/* Clamp a setpoint into [-lim, lim]; sets *limited when it clamped. */
static inline float arc_clamp(float angle_rad, float lim_rad, bool *limited)
{
    if (angle_rad > lim_rad) {
        *limited = true;
        return lim_rad;
    }
    if (angle_rad < -lim_rad) {
        *limited = true;
        return -lim_rad;
    }
    return angle_rad;
}

#endif
