/*
 * bench_main.c - the control step's cost on the Cortex-M4F, for
 * bench/step_cost_m4. Runs under `qemu-system-arm -M netduinoplus2
 * -icount shift=0 -semihosting-config enable=on,target=native`, where one
 * guest instruction is one nanosecond of virtual time and SysTick counts the
 * processor clock of that virtual time (QEMU models no DWT cycle counter).
 *
 * Calibration: a loop of a known instruction count gives instructions per
 * SysTick count (expected 1e9 / 168e6 = 5.95). Every measurement has the
 * cost of an empty measurement subtracted.
 *
 * Per valid drive mode and steering (table, continuous), BENCH_STEPS steps
 * over a fixed joystick sweep, pots following the previous setpoints:
 *   mode=crab steering=table m4_instr_per_step=N m4_instr_max=N app_instr_per_step=N
 * m4_instr_per_step: control_step() alone (mean); m4_instr_max: its worst
 * step; app_instr_per_step: app_step() with PIVOT_STATUS telemetry off
 * (failsafes, control step, STEER_CMD/DRIVE_CMD packed and queued, the 1 Hz
 * HEARTBEAT and PIVOT_COUNTERS amortised), the app driven as a port drives
 * it: MANUAL_CONTROL, a GCS HEARTBEAT and POT_FEEDBACK before every step.
 * Then the parts a step is made of ("part=cosf m4_instr=N": libm calls, one
 * wheel's filter_update, filter_command, pid_update; mean over the sweep,
 * call overhead included).
 * Output ends with "bench: done"; exit status 0, or 1 when no mode ran.
 */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "app.h"
#include "boot.h"
#include "control.h"
#include "drive.h"
#include "fmt.h"
#include "filter.h"
#include "hal.h"
#include "pid.h"
#include "pivot_can.h"
#include "pivot/mavlink.h"
#include "semihost.h"

#define BENCH_STEPS 1024u
#define SWEEP 64u
#define CALIB_LOOPS 200000u
#define CALIB_INSTR_PER_LOOP 2u /* subs + bne */

static const char *const k_mode_names[6] = {"?", "crab", "snake", "auto", "tank", "swerve"};
static const char *const k_steering_names[2] = {"table", "continuous"};

static app_t g_app;
static float g_js[SWEEP][3];
static uint32_t g_sink;

int hal_mavlink_write(const uint8_t *buf, size_t len)
{
    g_sink += (uint32_t)len + buf[0];
    return HAL_OK;
}

int hal_can_send(uint16_t id, const uint8_t *data, uint8_t dlc)
{
    g_sink += id + dlc + (dlc > 0u ? data[0] : 0u);
    return HAL_OK;
}

static void print_line(const char *s)
{
    semihost_write0(s);
    semihost_write0("\n");
}

/* 2 instructions per pass, exactly: the count the calibration divides by. */
static void known_loop(uint32_t n)
{
    __asm__ volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n)::"cc");
}

static uint64_t g_empty_counts; /* cost of one clock_cycles() pair */

static uint64_t measure_empty(void)
{
    uint64_t best = UINT64_MAX;
    for (int i = 0; i < 64; i++) {
        const uint64_t t0 = clock_cycles();
        const uint64_t t1 = clock_cycles();
        if (t1 - t0 < best) {
            best = t1 - t0;
        }
    }
    return best;
}

static void sweep_init(void)
{
    /* a circle of directions at two magnitudes, rotation on and off, the
     * centre, and full deflections: every branch of every mode */
    for (uint32_t i = 0; i < SWEEP; i++) {
        const float a = (float)i * (2.0f * PIVOT_PI / (float)SWEEP) * 3.0f;
        const float m = (i & 1u) != 0u ? 1.0f : 0.45f;
        g_js[i][0] = m * sinf(a);
        g_js[i][1] = m * cosf(a);
        g_js[i][2] = (i % 3u == 0u) ? 0.0f : 0.6f * sinf(0.5f * a);
        if (i % 16u == 5u) {
            g_js[i][0] = g_js[i][1] = g_js[i][2] = 0.0f;
        }
    }
}

static uint16_t counts_of(float angle_rad)
{
    const float c = POT_CENTER_COUNTS - POT_COUNTS_PER_RAD * angle_rad;
    return (uint16_t)(c < 5.0f ? 5.0f : (c > 1018.0f ? 1018.0f : roundf(c)));
}

static void set_mode(params_t *p, uint8_t mode, uint8_t steering)
{
    p->drive_mode = (float)mode;
    p->steering = (float)steering;
}

typedef struct {
    uint64_t total;
    uint64_t max;
} cost_t;

static void bench_control(uint8_t mode, uint8_t steering, float instr_per_count, cost_t *out)
{
    params_t p;
    params_defaults(&p);
    set_mode(&p, mode, steering);
    static control_t c;
    control_init(&c, &p);
    control_apply_params(&c, &p);
    control_in_t in;
    memset(&in, 0, sizeof in);
    control_out_t o;
    memset(&o, 0, sizeof o);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        in.pot_counts[k] = (uint16_t)POT_CENTER_COUNTS;
    }
    in.pots_fresh = true;
    out->total = 0u;
    out->max = 0u;
    uint64_t now_us = 0u;
    for (uint32_t i = 0; i < BENCH_STEPS + 16u; i++) {
        const uint32_t j = (i / 8u) % SWEEP; /* hold each stick for 8 steps */
        in.js.x = g_js[j][0];
        in.js.y = g_js[j][1];
        in.js.r = g_js[j][2];
        const uint64_t t0 = clock_cycles();
        control_step(&c, &p, &in, now_us, &o);
        const uint64_t t1 = clock_cycles();
        now_us += 5000u;
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            /* the pivots reach the last setpoint in one step: worst case for arcs */
            in.pot_counts[k] = counts_of(o.setpoint_rad[k]);
        }
        g_sink += o.flags;
        if (i >= 16u) { /* after warm-up */
            const uint64_t d = (t1 - t0 > g_empty_counts) ? t1 - t0 - g_empty_counts : 0u;
            out->total += d;
            if (d > out->max) {
                out->max = d;
            }
        }
    }
    out->total = (uint64_t)((float)out->total * instr_per_count / (float)BENCH_STEPS + 0.5f);
    out->max = (uint64_t)((float)out->max * instr_per_count + 0.5f);
}

/* The app as a port drives it: a ground station's MAVLink bytes on channel 0
 * (packed on channel 1, whose transmit sequence the app never uses) and CAN
 * frames, all outside the measured app_step(). */
static void feed_mavlink(const mavlink_message_t *m)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    const uint16_t n = mavlink_msg_to_send_buffer(buf, m);
    for (uint16_t i = 0; i < n; i++) {
        app_on_mavlink_byte(&g_app, 0u, buf[i]);
    }
}

static void feed_command(uint16_t command, float p1, float p2, float p3)
{
    mavlink_message_t m;
    mavlink_msg_command_long_pack_chan(255u, 190u, MAVLINK_COMM_1, &m, 1u, 1u, command, 0u, p1, p2,
                                       p3, 0.0f, 0.0f, 0.0f, 0.0f);
    feed_mavlink(&m);
}

static int16_t axis_raw(float v)
{
    return (int16_t)lroundf(v * 1000.0f);
}

/* One step's inputs: the sticks (MAVLink x forward = the note's y), a GCS
 * heartbeat, the pots. */
static void feed_inputs(const float js[3], const uint16_t pots[PIVOT_WHEELS])
{
    mavlink_message_t m;
    mavlink_msg_manual_control_pack_chan(255u, 190u, MAVLINK_COMM_1, &m, 1u, axis_raw(js[1]),
                                         axis_raw(js[0]), 0, axis_raw(js[2]), 0u, 0u, 0, 0, 0,
                                         0, 0, 0, 0, 0, 0);
    feed_mavlink(&m);
    mavlink_msg_heartbeat_pack_chan(255u, 190u, MAVLINK_COMM_1, &m, MAV_TYPE_GCS,
                                    MAV_AUTOPILOT_INVALID, 0u, 0u, MAV_STATE_ACTIVE);
    feed_mavlink(&m);
    const struct pivot_can_pot_feedback_t pf = {pots[0], pots[1], pots[2], pots[3]};
    uint8_t frame[8];
    if (pivot_can_pot_feedback_pack(frame, &pf, sizeof frame) == (int)PIVOT_CAN_POT_FEEDBACK_LENGTH) {
        app_on_can_frame(&g_app, PIVOT_CAN_POT_FEEDBACK_FRAME_ID, frame,
                         PIVOT_CAN_POT_FEEDBACK_LENGTH);
    }
}

static uint64_t bench_app(uint8_t mode, uint8_t steering, float instr_per_count)
{
    app_init(&g_app, 200u);
    feed_command(MAV_CMD_DO_SET_MODE, 1.0f, (float)mode, 0.0f);
    mavlink_message_t m;
    char id[MAVLINK_MSG_PARAM_SET_FIELD_PARAM_ID_LEN] = "STEER_TABLE";
    mavlink_msg_param_set_pack_chan(255u, 190u, MAVLINK_COMM_1, &m, 1u, 1u, id, (float)steering,
                                    MAV_PARAM_TYPE_REAL32);
    feed_mavlink(&m);
    feed_command(MAV_CMD_SET_MESSAGE_INTERVAL, (float)MAVLINK_MSG_ID_PIVOT_STATUS, -1.0f, 0.0f);
    uint16_t pots[PIVOT_WHEELS] = {512u, 512u, 512u, 512u};
    uint64_t total = 0u;
    uint64_t now_us = 0u;
    for (uint32_t i = 0; i < BENCH_STEPS + 16u; i++) {
        feed_inputs(g_js[(i / 8u) % SWEEP], pots);
        const uint64_t t0 = clock_cycles();
        app_step(&g_app, now_us);
        const uint64_t t1 = clock_cycles();
        now_us += 5000u;
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            pots[k] = counts_of(g_app.out.setpoint_rad[k]);
        }
        if (i >= 16u) {
            total += (t1 - t0 > g_empty_counts) ? t1 - t0 - g_empty_counts : 0u;
        }
    }
    return (uint64_t)((float)total * instr_per_count / (float)BENCH_STEPS + 0.5f);
}

static void put_u64(fmt_t *f, uint64_t v)
{
    fmt_int(f, v > 0x7FFFFFFFu ? 0x7FFFFFFF : (int32_t)v);
}

/* ---- the parts of a step: libm calls and one wheel's filter and PID ------ */

static volatile float g_vsink;

typedef enum { PART_SINF, PART_COSF, PART_ATAN2F, PART_SQRTF, PART_EXPF, PART_FILTER_UPDATE,
               PART_FILTER_COMMAND, PART_PID_UPDATE, PART_COUNT } part_t;
static const char *const k_part_names[PART_COUNT] = {
    "sinf", "cosf", "atan2f", "sqrtf", "expf", "filter_update", "filter_command", "pid_update"};

static uint64_t bench_part(part_t part, float instr_per_count)
{
    params_t p;
    params_defaults(&p);
    const filter_cfg_t fcfg = {p.kf_q_angle, p.kf_q_rate, p.kf_r, p.kf_gate,
                               p.kf_u_rate, p.kf_u_tau, p.kf_u_db, 0.0f, 0.0f};
    const pid_gains_t g = {p.steer_kp, p.steer_ki, p.steer_kd, p.steer_imax,
                           p.arc_lim_deg * PIVOT_DEG2RAD};
    pivot_filter_t f;
    filter_reset(&f);
    (void)filter_update(&f, &fcfg, 0.0f, 0.005f);
    pid_state_t pid;
    pid_reset(&pid);
    uint64_t total = 0u;
    for (uint32_t i = 0; i < BENCH_STEPS; i++) {
        const float a = g_js[i % SWEEP][0] * 2.5f; /* angles in [-2.5, 2.5] rad */
        const float b = g_js[i % SWEEP][1];
        float v = 0.0f;
        bool lim = false;
        const uint64_t t0 = clock_cycles();
        switch (part) {
        case PART_SINF: v = sinf(a); break;
        case PART_COSF: v = cosf(a); break;
        case PART_ATAN2F: v = atan2f(a, b); break;
        case PART_SQRTF: v = sqrtf(a * a + b * b); break;
        case PART_EXPF: v = expf(-0.005f / (0.03f + 0.01f * b)); break;
        case PART_FILTER_UPDATE: v = (float)filter_update(&f, &fcfg, 0.1f * a, 0.005f); break;
        case PART_FILTER_COMMAND: filter_command(&f, &fcfg, 0.3f * b, 0.005f); break;
        case PART_PID_UPDATE: v = pid_update(&pid, &g, 0.2f * a, 0.1f * b, 0.005f, &lim); break;
        case PART_COUNT: break;
        }
        const uint64_t t1 = clock_cycles();
        g_vsink = v;
        total += (t1 - t0 > g_empty_counts) ? t1 - t0 - g_empty_counts : 0u;
    }
    return (uint64_t)((float)total * instr_per_count / (float)BENCH_STEPS + 0.5f);
}

int main(void)
{
    clock_start();
    sweep_init();
    g_empty_counts = measure_empty();

    const uint64_t c0 = clock_cycles();
    known_loop(CALIB_LOOPS);
    const uint64_t c1 = clock_cycles();
    const uint64_t calib = c1 - c0 - g_empty_counts;
    const float instr_per_count =
        (float)(CALIB_LOOPS * CALIB_INSTR_PER_LOOP) / (float)(calib > 0u ? calib : 1u);

    char line[120];
    fmt_t f;
    fmt_init(&f, line, sizeof line);
    fmt_str(&f, "calibration: ");
    put_u64(&f, CALIB_LOOPS * CALIB_INSTR_PER_LOOP);
    fmt_str(&f, " instructions = ");
    put_u64(&f, calib);
    fmt_str(&f, " SysTick counts, instr_per_count=");
    fmt_float(&f, instr_per_count, 4);
    print_line(line);

    for (int part = 0; part < (int)PART_COUNT; part++) {
        fmt_init(&f, line, sizeof line);
        fmt_str(&f, "part=");
        fmt_str(&f, k_part_names[part]);
        fmt_str(&f, " m4_instr=");
        put_u64(&f, bench_part((part_t)part, instr_per_count));
        print_line(line);
    }

    int ran = 0;
    for (uint8_t mode = 1u; mode <= 5u; mode++) {
        if (!drive_mode_valid(mode)) {
            fmt_init(&f, line, sizeof line);
            fmt_str(&f, "mode=");
            fmt_str(&f, k_mode_names[mode]);
            fmt_str(&f, " skipped: not in this build");
            print_line(line);
            continue;
        }
        for (uint8_t s = 0u; s < 2u; s++) {
            cost_t c;
            bench_control(mode, s, instr_per_count, &c);
            const uint64_t app = bench_app(mode, s, instr_per_count);
            fmt_init(&f, line, sizeof line);
            fmt_str(&f, "mode=");
            fmt_str(&f, k_mode_names[mode]);
            fmt_str(&f, " steering=");
            fmt_str(&f, k_steering_names[s]);
            fmt_str(&f, " m4_instr_per_step=");
            put_u64(&f, c.total);
            fmt_str(&f, " m4_instr_max=");
            put_u64(&f, c.max);
            fmt_str(&f, " app_instr_per_step=");
            put_u64(&f, app);
            print_line(line);
            ran++;
        }
    }
    print_line(g_sink == 0xFFFFFFFFu ? "bench: done." : "bench: done");
    semihost_exit(ran > 0 ? 0u : 1u);
}
