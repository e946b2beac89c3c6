/*
 * filter.h - pivot angle estimate from pot readings.
 *
 * One estimator per pivot: state angle and angular rate. Readings outside
 * the pot's valid band never reach it (the control step treats them as a
 * pot fault). A reading whose innovation exceeds the gate is rejected and
 * counted; the estimate then coasts on its prediction.
 */
#ifndef PIVOT_FILTER_H
#define PIVOT_FILTER_H

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    float angle_rad;
    float rate_rads;
    float p[2][2]; /* covariance (Kalman) */
    bool primed;
    uint16_t rejects; /* wraps */
    uint8_t consecutive_rejects;
} pivot_filter_t;

typedef struct {
    float q_angle; /* process noise density, angle (rad^2/s) */
    float q_rate;  /* process noise density, rate (rad^2/s^3) */
    float r;       /* measurement variance (rad^2) */
    float gate;    /* innovation gate in standard deviations, 0 = off */
} filter_cfg_t;

void filter_reset(pivot_filter_t *f);

/* Predict over dt_s and correct with meas_rad.
 * Returns 0 when the reading was used, 1 when the gate rejected it.
 * Cost: bounded, a few dozen float operations. */
int filter_update(pivot_filter_t *f, const filter_cfg_t *cfg, float meas_rad, float dt_s);

#endif
