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
    return arc_select_inline(c, phi_rad, speed_frac, current_rad, lim_rad);
}
