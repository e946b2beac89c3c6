#include "failsafe.h"

#include <math.h>
#include <string.h>

void failsafe_init(failsafe_state_t *s)
{
    memset(s, 0, sizeof *s);
}

static bool sticks_near_zero(const joystick_t *js)
{
    return fabsf(js->x) <= FAILSAFE_NEAR_ZERO_AXIS && fabsf(js->y) <= FAILSAFE_NEAR_ZERO_AXIS &&
           fabsf(js->r) <= FAILSAFE_NEAR_ZERO_AXIS;
}

/* ms params via u32: no soft-float f2ulz on the M4 */
static uint64_t ms_to_us(float ms)
{
    return (uint64_t)(uint32_t)ms * 1000u;
}

static uint32_t link_failsafe(failsafe_state_t *s, const params_t *p, const joystick_t *js,
                              uint64_t now_us, uint32_t *events)
{
    uint32_t inhibit = 0;
    const bool stale = !s->manual_seen || (now_us - s->last_manual_us) > ms_to_us(p->fs_link_ms);
    if (stale) {
        if (s->manual_seen && !s->link_lost) {
            *events |= FS_EV_LINK_LOST;
        }
        s->link_lost = s->manual_seen;
        inhibit |= FLAG_LINK_LOSS;
    } else if (s->link_lost) {
        s->link_lost = false;
        s->throttle_wait = true;
    }
    if (s->throttle_wait) {
        if (sticks_near_zero(js)) {
            s->throttle_wait = false;
            *events |= FS_EV_LINK_BACK;
        } else {
            inhibit |= FLAG_THROTTLE_WAIT;
        }
    }
    return inhibit;
}

static uint32_t gcs_failsafe(failsafe_state_t *s, const params_t *p, uint64_t now_us,
                             uint32_t *events)
{
    if (!s->gcs_seen || (now_us - s->last_gcs_hb_us) > ms_to_us(p->fs_gcs_ms)) {
        if (s->gcs_seen && !s->gcs_lost) {
            *events |= FS_EV_GCS_LOST;
        }
        s->gcs_lost = s->gcs_seen;
        return FLAG_GCS_LOST;
    }
    s->gcs_lost = false;
    return 0u;
}

uint32_t failsafe_update(failsafe_state_t *s, const params_t *p, const failsafe_in_t *in,
                         uint64_t now_us, uint32_t *events)
{
    *events = 0u;
    if (in->manual_fresh) {
        s->manual_seen = true;
        s->last_manual_us = now_us;
    }
    if (in->pots_fresh) {
        s->pot_seen = true;
        s->last_pot_us = now_us;
    }
    if (in->gcs_fresh) {
        s->gcs_seen = true;
        s->last_gcs_hb_us = now_us;
    }
    uint32_t inhibit = 0;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        if (s->stalled[k]) {
            inhibit |= FLAG_STALL(k);
        }
    }
    inhibit |= link_failsafe(s, p, in->js, now_us, events);
    if (!s->pot_seen || (now_us - s->last_pot_us) > ms_to_us(p->fs_can_ms)) {
        inhibit |= FLAG_CAN_LOSS;
    }
    inhibit |= gcs_failsafe(s, p, now_us, events);
    return inhibit;
}

void failsafe_watch_stalls(failsafe_state_t *s, const params_t *p,
                           const uint16_t pot_counts[PIVOT_WHEELS],
                           const float steer_cmd[PIVOT_WHEELS], uint64_t now_us, uint32_t *events)
{
    *events = 0u;
    const uint64_t stall_us = ms_to_us(p->stall_ms);
    const float lim_rad = p->arc_lim_deg * PIVOT_DEG2RAD;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        /* the raw pot, not the estimate: did the pivot physically move? */
        const float est = control_pot_to_rad(p, k, pot_counts[k]);
        const bool pushing = fabsf(steer_cmd[k]) >= p->stall_cmd;
        if (s->stalled[k] || !pushing) {
            s->stall_watch[k] = false;
            continue;
        }
        if (!s->stall_watch[k] || fabsf(est - s->stall_ref_rad[k]) > FAILSAFE_STALL_MOVE_RAD) {
            s->stall_watch[k] = true; /* (re)start the window where the pivot is now */
            s->stall_since_us[k] = now_us;
            s->stall_last_us[k] = now_us;
            s->stall_ref_rad[k] = est;
            s->stall_travel_rad[k] = 0.0f;
            continue;
        }
        /* where the motor model puts the pivot if its pot is wrong (stuck) */
        const float dt_s = (float)(uint32_t)(now_us - s->stall_last_us[k]) * 1e-6f;
        s->stall_last_us[k] = now_us;
        const float step_rad = steer_cmd[k] * p->kf_u_rate * dt_s;
        s->stall_travel_rad[k] += step_rad;
        /* with the command now going out (it runs until the next step) */
        const float where = s->stall_ref_rad[k] + s->stall_travel_rad[k] + step_rad;
        const bool past_limit = fabsf(where) >= lim_rad;
        if (past_limit || now_us - s->stall_since_us[k] >= stall_us) {
            s->stalled[k] = true;
            *events |= FS_EV_STALL(k);
        }
    }
}

void failsafe_clear_stalls(failsafe_state_t *s)
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        s->stalled[k] = false;
        s->stall_watch[k] = false;
    }
}
