#include "control.h"

#include <math.h>

#include "fastmath.h"

#define DEFAULT_DT_S 0.005f

static float clamp1(float v)
{
    return v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
}

float control_pot_to_rad(const params_t *p, int k, uint16_t counts)
{
    const float ofs[PIVOT_WHEELS] = {p->pot1_ofs, p->pot2_ofs, p->pot3_ofs, p->pot4_ofs};
    return (POT_CENTER_COUNTS + ofs[k] - (float)counts) / POT_COUNTS_PER_RAD;
}

static void fill_drive_cfg(drive_cfg_t *d, const params_t *p)
{
    d->mode = (uint8_t)p->drive_mode;
    d->orientation = (uint8_t)p->orientation;
    d->steering = (uint8_t)p->steering;
    d->lim_rad = p->arc_lim_deg * PIVOT_DEG2RAD;
    d->deadband = p->deadband;
    d->wheel_base_in = p->wheel_base_in;
    d->track_in = p->track_in;
}

void control_init(control_t *c, const params_t *p)
{
    fill_drive_cfg(&c->drive_cfg, p);
    drive_configure(&c->drive_cfg);
    const float zero[PIVOT_WHEELS] = {0.0f, 0.0f, 0.0f, 0.0f};
    drive_reset(&c->drive, zero);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        filter_reset(&c->filter[k]);
        pid_reset(&c->pid[k]);
        c->setpoint_rad[k] = 0.0f;
    }
    c->last_us = 0;
    c->dt_us = 0;
    c->dt_s = DEFAULT_DT_S;
    c->decay_dt = 0.0f;
    c->decay_tau = 0.0f;
    c->decay = 0.0f;
    c->started = false;
    c->lft = (p->lft < 0.0f) ? -1 : 1;
}

void control_apply_params(control_t *c, const params_t *p)
{
    drive_cfg_t d;
    fill_drive_cfg(&d, p);
    const bool geometry = (d.wheel_base_in > c->drive_cfg.wheel_base_in ||
                           d.wheel_base_in < c->drive_cfg.wheel_base_in ||
                           d.track_in > c->drive_cfg.track_in || d.track_in < c->drive_cfg.track_in ||
                           d.lim_rad > c->drive_cfg.lim_rad || d.lim_rad < c->drive_cfg.lim_rad);
    const bool travel = d.mode != c->drive_cfg.mode || d.orientation != c->drive_cfg.orientation;
    c->drive_cfg = d;
    if (geometry) {
        drive_configure(&c->drive_cfg);
    }
    if (travel) {
        float est[PIVOT_WHEELS];
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            est[k] = c->filter[k].angle_rad;
        }
        drive_reset(&c->drive, est);
    }
    c->lft = (p->lft < 0.0f) ? -1 : 1;
}

void control_step(control_t *c, const params_t *p, const control_in_t *in, uint64_t now_us,
                  control_out_t *out)
{
    /* dt from the interval, converted only when it changed */
    const uint64_t dt_us = (c->started && now_us > c->last_us) ? now_us - c->last_us : 0u;
    if (dt_us != c->dt_us) {
        c->dt_us = dt_us;
        c->dt_s = dt_us == 0u ? DEFAULT_DT_S
                              : (dt_us <= UINT32_MAX ? (float)(uint32_t)dt_us : (float)dt_us) * 1e-6f;
    }
    const float dt_s = c->dt_s;
    c->last_us = now_us;

    /* the motor model's decay over this step, once for all four filters and
     * only when the step or the time constant changed */
    if (dt_s < c->decay_dt || dt_s > c->decay_dt || p->kf_u_tau < c->decay_tau ||
        p->kf_u_tau > c->decay_tau) {
        c->decay_dt = dt_s;
        c->decay_tau = p->kf_u_tau;
        c->decay = p->kf_u_tau > 0.0f ? expf(-dt_s / p->kf_u_tau) : 0.0f;
    }
    const filter_cfg_t fcfg = {p->kf_q_angle, p->kf_q_rate, p->kf_r, p->kf_gate,
                               p->kf_u_rate, p->kf_u_tau, p->kf_u_db, dt_s, c->decay};
    filter_step_t fk; /* the filters' dt-only terms, once for the four */
    filter_step_prepare(&fk, &fcfg, dt_s, true, c->decay);
    const bool kf_on = p->kf_enable > 0.5f;
    const float ofs[PIVOT_WHEELS] = {p->pot1_ofs, p->pot2_ofs, p->pot3_ofs, p->pot4_ofs};
    const float pot_min = p->pot_min;
    const float pot_max = p->pot_max;
    uint32_t flags = in->inhibit;
    float est[PIVOT_WHEELS];
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        pivot_filter_t *f = &c->filter[k];
        const float cnt = (float)in->pot_counts[k];
        if (!(cnt >= pot_min && cnt <= pot_max)) {
            flags |= FLAG_POT_FAULT(k);
            f->primed = false; /* re-initialise on the first valid reading */
        } else if (in->pots_fresh || !f->primed) {
            /* as control_pot_to_rad */
            const float meas_rad = (POT_CENTER_COUNTS + ofs[k] - cnt) / POT_COUNTS_PER_RAD;
            if (!kf_on) {
                filter_bypass(f, meas_rad);
            } else if (fk.update_ok) {
                (void)filter_update_step(f, &fk, meas_rad); /* counts rejects */
            }
        }
        est[k] = f->angle_rad;
        out->estimate_rad[k] = est[k];
    }
    if (!c->started) {
        /* first step: hold where the pivots are */
        drive_reset(&c->drive, est);
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            c->setpoint_rad[k] = est[k];
        }
        c->started = true;
    }

    /* Setpoints follow the stick unless a fault or failsafe freezes them. */
    const bool freeze = (flags & (FLAG_POT_FAULT_ANY | FLAG_LINK_LOSS | FLAG_CAN_LOSS)) != 0u;
    float speed[PIVOT_WHEELS];
    bool limited = false;
    const steer_test_t *t = &in->test;
    /* a steer test is a bench job: it runs without a joystick link (drive stays 0) */
    const bool testing = (flags & (FLAG_POT_FAULT_ANY | FLAG_CAN_LOSS)) == 0u &&
                         t->kind != STEER_TEST_OFF && t->wheel < PIVOT_WHEELS;
    if (testing) {
        /* one pivot to the test angle, the limp ones' setpoints follow them; the
         * drive logic restarts from where the pivots are when the test ends */
        drive_reset(&c->drive, est);
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            const bool mine = k == (int)t->wheel && t->kind == STEER_TEST_ANGLE;
            c->setpoint_rad[k] = mine ? arc_clamp(t->angle_rad, c->drive_cfg.lim_rad, &limited)
                                      : est[k];
            speed[k] = 0.0f;
        }
        flags |= FLAG_STEER_TEST;
    } else if ((flags & FLAG_BOOT_WAIT) != 0u) {
        /* no motor until the sticks were seen near zero: the setpoints stay where
         * the pivots are, so nothing jumps when the wait ends */
        drive_reset(&c->drive, est);
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            c->setpoint_rad[k] = arc_clamp(est[k], c->drive_cfg.lim_rad, &limited);
            speed[k] = 0.0f;
        }
    } else if (!freeze) {
        drive_out_t d;
        drive_compute(&c->drive, &c->drive_cfg, &in->js, est, &d);
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            c->setpoint_rad[k] = d.m[k].angle_rad;
            speed[k] = d.m[k].speed_frac;
        }
        limited = d.arc_limited;
    } else {
        /* held, but never outside the soft limit: it may have been lowered meanwhile */
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            c->setpoint_rad[k] = arc_clamp(c->setpoint_rad[k], c->drive_cfg.lim_rad, &limited);
            speed[k] = 0.0f;
        }
    }
    if (limited) {
        flags |= FLAG_ARC_LIMIT;
    }

    /* Drive interlock: hold drive while any pivot is far off its setpoint,
     * scale by cos(error) below that. */
    const float hold_rad = p->hold_deg * PIVOT_DEG2RAD;
    float err[PIVOT_WHEELS];
    bool far = false;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        err[k] = c->setpoint_rad[k] - est[k];
        far = far || fabsf(err[k]) > hold_rad;
    }
    if (far) {
        flags |= FLAG_DRIVE_INTERLOCK;
    }
    const bool drive_off =
        far || freeze || (flags & (FLAG_STALL_ANY | FLAG_THROTTLE_WAIT | FLAG_BOOT_WAIT)) != 0u;
    const bool steer_off = !testing && (flags & FLAG_BOOT_WAIT) != 0u; /* a bench test may */

    const pid_gains_t g = {p->steer_kp, p->steer_ki, p->steer_kd, p->steer_imax,
                           p->arc_lim_deg * PIVOT_DEG2RAD};
    pid_step_t pk; /* dt folded into the gains, once for the four */
    pid_step_prepare(&pk, &g, dt_s);
    const float lft = (float)c->lft;
    bool at_limit = false;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        float u = pid_update_step(&c->pid[k], &pk, c->setpoint_rad[k], est[k], &at_limit);
        if (testing && (k != (int)t->wheel || t->kind == STEER_TEST_OPEN)) {
            u = k == (int)t->wheel ? clamp1(t->cmd) : 0.0f; /* open loop, or limp */
            pid_reset(&c->pid[k]);
        }
        if (steer_off || (flags & (FLAG_POT_FAULT(k) | FLAG_STALL(k) | FLAG_CAN_LOSS)) != 0u) {
            u = 0.0f;
            pid_reset(&c->pid[k]);
        }
        out->steer_cmd[k] = u;
        filter_command_step(&c->filter[k], &fk, u); /* the filter's control input */
        /* not far: |err| <= DRV_HOLD_DEG <= 90 deg, inside fm_cosf_small's range */
        const float rolling = drive_off ? 0.0f : speed[k] * fm_cosf_small(err[k]);
        out->drive_cmd[k] = clamp1(rolling * k_motor_wiring[k] * lft);
        out->setpoint_rad[k] = c->setpoint_rad[k];
    }
    if (at_limit) {
        flags |= FLAG_ARC_LIMIT;
    }
    out->flags = flags;
}
