#include "calibrate.h"

#include <math.h>
#include <string.h>

#define CAL_MAX_SAMPLES 1000000u /* keeps n * sum(c^2) inside 64 bits */

void cal_start(cal_t *c, const params_t *p, uint64_t now_us)
{
    memset(c, 0, sizeof *c);
    c->phase = CAL_SETTLE;
    c->phase_start_us = now_us;
    c->sample_us = (uint32_t)p->cal_time_ms * 1000u;
}

void cal_abort(cal_t *c)
{
    c->phase = CAL_IDLE;
}

bool cal_running(const cal_t *c)
{
    return c->phase != CAL_IDLE && c->phase != CAL_DONE;
}

static void next_phase(cal_t *c, uint8_t phase, uint64_t now_us)
{
    c->phase = phase;
    c->phase_start_us = now_us;
}

static void take_sample(cal_t *c, const uint16_t pot_counts[PIVOT_WHEELS], bool fresh)
{
    if (!fresh) {
        return;
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        if (c->n[k] < CAL_MAX_SAMPLES) {
            const uint32_t v = pot_counts[k];
            c->n[k]++;
            c->sum[k] += v;
            c->sumsq[k] += (uint64_t)v * v;
        }
    }
}

static void judge(cal_t *c, const params_t *p)
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        cal_wheel_t *w = &c->wheel[k];
        const uint32_t n = c->n[k];
        w->samples = n;
        if (n >= 2u) {
            const int64_t d = (int64_t)c->sum[k] - (int64_t)POT_CENTER_COUNTS * (int64_t)n;
            w->offset_counts = (float)((double)d / (double)n);
            /* n * sum(c^2) - (sum c)^2 >= 0 exactly, in integers */
            const uint64_t s = c->sum[k];
            const uint64_t num = (uint64_t)n * c->sumsq[k] - s * s;
            const double var = (double)num / ((double)n * (double)(n - 1u));
            w->noise_counts = (float)sqrt(var);
            w->sigma_counts = (float)sqrt(var / (double)n);
        }
        if (c->mn[k] > 0u && n > 0u) {
            const double moved = (double)c->msum[k] / (double)c->mn[k];
            const double before = (double)c->sum[k] / (double)n;
            w->move_counts = (float)(moved - before);
        }
        if (c->fault[k] || n < CAL_MIN_SAMPLES || c->mn[k] == 0u) {
            w->verdict = CAL_POT_FAULT;
        } else if (w->noise_counts > p->cal_noise_max) {
            w->verdict = CAL_NOISY;
        } else if (fabsf(w->offset_counts) > p->pot_ofs_max) {
            w->verdict = CAL_OFFSET_RANGE;
        } else if (w->move_counts > CAL_MOVE_MIN_COUNTS) {
            w->verdict = CAL_REVERSED;
        } else if (w->move_counts > -CAL_MOVE_MIN_COUNTS) {
            w->verdict = CAL_NO_MOVE;
        } else {
            w->verdict = CAL_OK;
        }
    }
}

bool cal_step(cal_t *c, const params_t *p, const uint16_t pot_counts[PIVOT_WHEELS], bool fresh,
              uint64_t now_us, float steer_cmd[PIVOT_WHEELS])
{
    float u = 0.0f;
    if (!cal_running(c)) {
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            steer_cmd[k] = 0.0f;
        }
        return false;
    }
    const uint64_t in_phase_us = now_us >= c->phase_start_us ? now_us - c->phase_start_us : 0u;
    bool finished = false;

    /* a pot outside its valid band at any time during the run is a fault */
    if (fresh) {
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            const float v = (float)pot_counts[k];
            if (v < p->pot_min || v > p->pot_max) {
                c->fault[k] = true;
            }
        }
    }

    switch (c->phase) {
    case CAL_SETTLE:
        if (in_phase_us >= CAL_SETTLE_US) {
            next_phase(c, CAL_SAMPLE, now_us); /* and this step's frame is the first sample */
            take_sample(c, pot_counts, fresh);
        }
        break;
    case CAL_SAMPLE:
        if (in_phase_us >= c->sample_us) {
            next_phase(c, CAL_MOVE_OUT, now_us);
            u = CAL_MOVE_CMD;
        } else {
            take_sample(c, pot_counts, fresh);
        }
        break;
    case CAL_MOVE_OUT:
        if (in_phase_us >= CAL_MOVE_US) {
            next_phase(c, CAL_MOVE_PAUSE, now_us);
        } else {
            u = CAL_MOVE_CMD;
        }
        break;
    case CAL_MOVE_PAUSE:
        if (in_phase_us >= CAL_MOVE_PAUSE_US) {
            next_phase(c, CAL_MOVE_MEASURE, now_us);
        }
        break;
    case CAL_MOVE_MEASURE:
        if (in_phase_us >= CAL_MOVE_SAMPLE_US) {
            next_phase(c, CAL_MOVE_BACK, now_us);
            u = -CAL_MOVE_CMD;
        } else if (fresh) {
            for (int k = 0; k < PIVOT_WHEELS; k++) {
                if (c->mn[k] < CAL_MAX_SAMPLES) {
                    c->mn[k]++;
                    c->msum[k] += pot_counts[k];
                }
            }
        }
        break;
    case CAL_MOVE_BACK:
        if (in_phase_us >= CAL_MOVE_US) {
            next_phase(c, CAL_RETURN, now_us);
        } else {
            u = -CAL_MOVE_CMD;
        }
        break;
    case CAL_RETURN:
        if (in_phase_us >= CAL_RETURN_US) {
            judge(c, p);
            next_phase(c, CAL_DONE, now_us);
            finished = true;
        }
        break;
    default:
        break;
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        steer_cmd[k] = u;
    }
    return finished;
}

bool cal_all_ok(const cal_t *c)
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        if (c->wheel[k].verdict != CAL_OK) {
            return false;
        }
    }
    return true;
}

const char *cal_verdict_text(uint8_t verdict)
{
    switch (verdict) {
    case CAL_OK:
        return "ok";
    case CAL_NOISY:
        return "too noisy";
    case CAL_OFFSET_RANGE:
        return "offset beyond POT_OFS_MAX";
    case CAL_REVERSED:
        return "reversed pot";
    case CAL_POT_FAULT:
        return "pot fault";
    case CAL_NO_MOVE:
        return "did not move";
    default:
        return "unknown";
    }
}
