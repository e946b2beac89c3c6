/*
 * geometry.h - the robot's fixed conventions, written down once.
 *
 * Physical wheel k = 0..3 in C (1..4 on every wire): right-rear (SE),
 * left-rear (SW), left-front (NW), right-front (NE), long axis toward N.
 * Body frame: x toward N, y to the left, angles CCW positive.
 */
#ifndef PIVOT_GEOMETRY_H
#define PIVOT_GEOMETRY_H

#include <stdint.h>

#define PIVOT_WHEELS 4

#define PIVOT_PI 3.14159265358979f
#define PIVOT_DEG2RAD (PIVOT_PI / 180.0f)
#define PIVOT_RAD2DEG (180.0f / PIVOT_PI)

/* Pot: c = 512 - K_c * angle + offset (10-bit, 270 degree arc). */
#define POT_CENTER_COUNTS 512.0f
#define POT_COUNTS_PER_RAD (1024.0f / (1.5f * PIVOT_PI))
#define POT_VOLTS_PER_RAD (5.0f / (1.5f * PIVOT_PI))
#define POT_ARC_END_RAD (0.75f * PIVOT_PI)

/* Drive motor wiring seen in orientation 1: right side forward-positive,
 * left side mirrored. With the note's LFT this gives its side signs. */
static const float k_motor_wiring[PIVOT_WHEELS] = {1.0f, -1.0f, -1.0f, 1.0f};

/* Sign of each wheel's body-frame position: x (toward N), y (left). */
static const float k_wheel_sx[PIVOT_WHEELS] = {-1.0f, -1.0f, 1.0f, 1.0f};
static const float k_wheel_sy[PIVOT_WHEELS] = {-1.0f, 1.0f, 1.0f, -1.0f};

/* Physical wheel (0-based) at relative position j (0-based: rear-right,
 * rear-left, front-left, front-right) for orientation o (1..4). */
static inline uint8_t wheel_of_relative(uint8_t j, uint8_t orientation)
{
    return (uint8_t)((j + (uint8_t)(orientation - 1u)) % 4u);
}

/* The joystick frame turned into the body frame: 0, -pi/2, pi, +pi/2. */
static inline float orientation_yaw_rad(uint8_t orientation)
{
    static const float yaw[4] = {0.0f, -0.5f * PIVOT_PI, PIVOT_PI, 0.5f * PIVOT_PI};
    return yaw[(orientation - 1u) & 3u];
}

#endif
