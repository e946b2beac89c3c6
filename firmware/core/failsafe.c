#include "failsafe.h"

#include <math.h>
#include <string.h>

void failsafe_init(failsafe_state_t *s)
{
    memset(s, 0, sizeof *s);
    s->boot_wait = true;
}

bool failsafe_sticks_near_zero(const joystick_t *js)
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
        if (failsafe_sticks_near_zero(js)) {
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
    if (s->boot_wait) {
        /* the arrival counts, not the sticks at the step: a neutral message the
         * next one replaced before the step was still the driver at neutral */
        if (in->neutral_fresh) {
            s->boot_wait = false;
            *events |= FS_EV_BOOT_CLEAR;
        } else {
            inhibit |= FLAG_BOOT_WAIT;
        }
    }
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

/* The travel rule: true when the commanded travel since the pot last moved
 * FAILSAFE_STALL_MOVE_RAD would put the pivot past the soft limit. */
static bool travel_past_limit(failsafe_state_t *s, const params_t *p, int k, float pot_rad,
                              float steer, uint64_t now_us)
{
    if (!s->travel_valid[k] || fabsf(pot_rad - s->travel_ref_rad[k]) > FAILSAFE_STALL_MOVE_RAD) {
        s->travel_valid[k] = true; /* the pot moved: it works, count from here */
        s->travel_ref_rad[k] = pot_rad;
        s->travel_rad[k] = 0.0f;
        s->travel_last_us[k] = now_us;
        return false;
    }
    const float dt_s = (float)(uint32_t)(now_us - s->travel_last_us[k]) * 1e-6f;
    s->travel_last_us[k] = now_us;
    /* the filter's motor model (KF_U_RATE rad/s per unit command) for the pushes
     * only (|steer| >= STALL_CMD): a binding pivot held by a smaller command
     * does not move and must not count as travel */
    const float u = fabsf(steer) >= p->stall_cmd ? steer : 0.0f;
    const float step_rad = u * p->kf_u_rate * dt_s;
    s->travel_rad[k] += step_rad;
    /* with the command now going out: it runs until the next step */
    const float where = s->travel_ref_rad[k] + s->travel_rad[k] + step_rad;
    const float lim_rad = p->arc_lim_deg * PIVOT_DEG2RAD + FAILSAFE_STALL_OVERRUN_RAD;
    return fabsf(where) >= lim_rad && where * u > 0.0f; /* pushing further out */
}

void failsafe_watch_stalls(failsafe_state_t *s, const params_t *p,
                           const uint16_t pot_counts[PIVOT_WHEELS],
                           const float steer_cmd[PIVOT_WHEELS], uint64_t now_us, uint32_t *events)
{
    *events = 0u;
    const uint64_t stall_us = ms_to_us(p->stall_ms);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        /* the raw pot, not the estimate: did the pivot physically move? */
        const float est = control_pot_to_rad(p, k, pot_counts[k]);
        if (s->stalled[k]) {
            s->stall_watch[k] = false;
            continue;
        }
        bool stall = travel_past_limit(s, p, k, est, steer_cmd[k], now_us);
        const bool pushing = fabsf(steer_cmd[k]) >= p->stall_cmd;
        if (!pushing) {
            s->stall_watch[k] = false;
        } else if (!s->stall_watch[k] ||
                   fabsf(est - s->stall_ref_rad[k]) > FAILSAFE_STALL_MOVE_RAD) {
            s->stall_watch[k] = true; /* (re)start the window where the pivot is now */
            s->stall_since_us[k] = now_us;
            s->stall_ref_rad[k] = est;
        } else if (now_us - s->stall_since_us[k] >= stall_us) {
            stall = true;
        }
        if (stall) {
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
        s->travel_valid[k] = false;
    }
}
