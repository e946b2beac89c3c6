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

#include <stdbool.h>
#include <stdint.h>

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

/* Clamp a setpoint into [-lim, lim]; sets *limited when it clamped. */
float arc_clamp(float angle_rad, float lim_rad, bool *limited);

#endif
