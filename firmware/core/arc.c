#include "arc.h"

#include <math.h>

#include "geometry.h"

float arc_wrap(float a_rad)
{
    if (!isfinite(a_rad)) {
        return 0.0f;
    }
    if (a_rad > -PIVOT_PI && a_rad <= PIVOT_PI) {
        return a_rad; /* the common case (atan2 results): no fmodf */
    }
    a_rad = fmodf(a_rad, 2.0f * PIVOT_PI);
    if (a_rad > PIVOT_PI) {
        a_rad -= 2.0f * PIVOT_PI;
    } else if (a_rad <= -PIVOT_PI) {
        a_rad += 2.0f * PIVOT_PI;
    }
    return a_rad;
}

module_state_t arc_select(arc_choice_t *c, float phi_rad, float speed_frac,
                          float current_rad, float lim_rad)
{
    const float phi = arc_wrap(phi_rad);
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

float arc_clamp(float angle_rad, float lim_rad, bool *limited)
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
