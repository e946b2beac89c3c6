#include "filter.h"

#include <math.h>

/* Placeholder estimator of the foundation: an alpha-beta filter with the
 * same state and interface as the Kalman filter that replaces it. */
#define AB_ALPHA 0.5f
#define AB_BETA 0.05f

void filter_reset(pivot_filter_t *f)
{
    f->angle_rad = 0.0f;
    f->rate_rads = 0.0f;
    f->p[0][0] = 1.0f;
    f->p[0][1] = 0.0f;
    f->p[1][0] = 0.0f;
    f->p[1][1] = 1.0f;
    f->primed = false;
    f->rejects = 0;
    f->consecutive_rejects = 0;
}

int filter_update(pivot_filter_t *f, const filter_cfg_t *cfg, float meas_rad, float dt_s)
{
    (void)cfg;
    if (!f->primed) {
        f->angle_rad = meas_rad;
        f->rate_rads = 0.0f;
        f->primed = true;
        return 0;
    }
    const float pred = f->angle_rad + f->rate_rads * dt_s;
    const float innov = meas_rad - pred;
    f->angle_rad = pred + AB_ALPHA * innov;
    f->rate_rads += (AB_BETA / dt_s) * innov;
    return 0;
}
