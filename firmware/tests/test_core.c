/* test_core.c - arc rules, PID limit rule, pot conversion, PCF framing,
 * params: black-box through the public headers, with hand-computed values. */
#include <string.h>

#include "arc.h"
#include "control.h"
#include "drive.h"
#include "fastmath.h"
#include "geometry.h"
#include "params.h"
#include "pcf.h"
#include "pid.h"
#include "unit.h"

static const float DEG = PIVOT_DEG2RAD;

static void test_arc_select(void)
{
    const float lim = 130.0f * DEG;
    arc_choice_t c = {false, false};
    /* straight ahead: direct */
    module_state_t m = arc_select(&c, 0.0f, 1.0f, 0.0f, lim);
    CHECK_NEAR(0.0, m.angle_rad, 1e-6);
    CHECK_NEAR(1.0, m.speed_frac, 1e-6);
    /* 135 deg (rear-left) is beyond the soft limit: reversed, -45 deg */
    m = arc_select(&c, 135.0f * DEG, 1.0f, 0.0f, lim);
    CHECK_NEAR(-45.0, m.angle_rad / DEG, 1e-4);
    CHECK_NEAR(-1.0, m.speed_frac, 1e-6);
    /* sweeping back to 90 keeps the reversed choice (hysteresis) */
    m = arc_select(&c, 90.0f * DEG, 1.0f, -45.0f * DEG, lim);
    CHECK_NEAR(-90.0, m.angle_rad / DEG, 1e-4);
    CHECK(c.reversed);
    /* at 40 deg the reversed choice (-140) is out of reach: direct again */
    m = arc_select(&c, 40.0f * DEG, 1.0f, -90.0f * DEG, lim);
    CHECK_NEAR(40.0, m.angle_rad / DEG, 1e-4);
    CHECK(!c.reversed);
    /* straight back: reversed at 0 */
    arc_choice_t c2 = {false, false};
    m = arc_select(&c2, PIVOT_PI, 0.5f, 0.0f, lim);
    CHECK_NEAR(0.0, m.angle_rad, 1e-5);
    CHECK_NEAR(-0.5, m.speed_frac, 1e-6);
    /* first choice in the overlap goes to the closer angle */
    arc_choice_t c3 = {false, false};
    m = arc_select(&c3, 90.0f * DEG, 1.0f, -80.0f * DEG, lim);
    CHECK_NEAR(-90.0, m.angle_rad / DEG, 1e-4);
    /* a full slow sweep never leaves the limit and switches a bounded number of times */
    arc_choice_t c4 = {false, false};
    int switches = 0;
    bool last = false;
    float cur = 0.0f;
    for (int i = 0; i <= 7200; i++) {
        const float phi = (float)i * 0.1f * DEG;
        m = arc_select(&c4, phi, 1.0f, cur, lim);
        cur = m.angle_rad;
        CHECK(fabsf(m.angle_rad) <= lim + 1e-6f);
        if (i > 0 && c4.reversed != last) {
            switches++;
        }
        last = c4.reversed;
    }
    /* two turns: one switch per half turn at most */
    CHECK(switches <= 4);
    CHECK(switches >= 3);
}

static void test_pid_limit(void)
{
    const pid_gains_t g = {4.0f, 2.0f, 0.0f, 0.2f, 130.0f * DEG};
    pid_state_t s;
    pid_reset(&s);
    bool lim = false;
    /* at +131 deg asked to go to... +130 is fine (pushes back), but a setpoint
     * beyond it must not push further */
    float u = pid_update(&s, &g, 135.0f * DEG, 131.0f * DEG, 0.005f, &lim);
    CHECK_NEAR(0.0, u, 1e-9);
    CHECK(lim);
    lim = false;
    u = pid_update(&s, &g, 100.0f * DEG, 131.0f * DEG, 0.005f, &lim);
    CHECK(u < 0.0f);
    CHECK(!lim);
    /* wind-up bounded */
    pid_reset(&s);
    for (int i = 0; i < 10000; i++) {
        u = pid_update(&s, &g, 0.01f, 0.0f, 0.005f, &lim);
    }
    CHECK(s.integral <= 0.2f + 1e-6f);
    CHECK(u <= 1.0f);
    /* NaN input: zero output */
    u = pid_update(&s, &g, NAN, 0.0f, 0.005f, &lim);
    CHECK_NEAR(0.0, u, 0.0);
}

static void test_pot(void)
{
    params_t p;
    params_defaults(&p);
    CHECK_NEAR(0.0, control_pot_to_rad(&p, 0, 512), 1e-6);
    /* c = 512 - 217.29 * pi/2 = 170.68 */
    CHECK_NEAR(PIVOT_PI / 2, control_pot_to_rad(&p, 0, 171), 0.002);
    p.pot2_ofs = 10.0f;
    CHECK_NEAR(0.0, control_pot_to_rad(&p, 1, 522), 1e-6);
}

static void test_pcf(void)
{
    const uint8_t data[8] = {1, 2, 3, 0xA5, 5, 6, 7, 8};
    uint8_t wire[64];
    size_t n = pcf_encode(0x110, data, 8, wire);
    CHECK(n == 12u);
    /* garbage, then a frame, then a corrupted frame, then a good one */
    uint8_t stream[64];
    size_t len = 0;
    stream[len++] = 0x00;
    stream[len++] = 0xA5;
    memcpy(&stream[len], wire, n);
    len += n;
    memcpy(&stream[len], wire, n);
    stream[len + 5] ^= 0xFF;
    len += n;
    memcpy(&stream[len], wire, n);
    len += n;
    pcf_decoder_t d;
    pcf_decoder_init(&d);
    int frames = 0;
    for (size_t i = 0; i < len; i++) {
        pcf_frame_t f;
        if (pcf_feed(&d, stream[i], &f) == 1) {
            frames++;
            CHECK(f.id == 0x110u);
            CHECK(f.dlc == 8u);
            CHECK(memcmp(f.data, data, 8) == 0);
        }
    }
    CHECK(frames == 2);
    CHECK(d.bad_frames > 0u);
    CHECK(pcf_encode(0x800, data, 8, wire) == 0u);
    CHECK(pcf_encode(0x100, data, 9, wire) == 0u);
    /* CRC-8/SMBUS check value of "123456789" */
    CHECK(pcf_crc8((const uint8_t *)"123456789", 9) == 0xF4u);
}

static void test_params(void)
{
    params_t p;
    params_defaults(&p);
    const int i = params_find("ARC_LIM_DEG", 11);
    CHECK(i >= 0);
    CHECK(params_set(&p, (uint16_t)i, 136.0f) == PARAMS_ERANGE);
    CHECK_NEAR(130.0, p.arc_lim_deg, 0.0);
    CHECK(params_set(&p, (uint16_t)i, NAN) == PARAMS_ENAN);
    CHECK(params_set(&p, (uint16_t)i, INFINITY) == PARAMS_ENAN);
    CHECK(params_set(&p, (uint16_t)i, 120.0f) == 0);
    CHECK_NEAR(120.0, p.arc_lim_deg, 0.0);
    const int o = params_find("DRV_ORIENT", 16);
    CHECK(params_set(&p, (uint16_t)o, 2.5f) == PARAMS_EINT);
    CHECK(params_find("NO_SUCH", 7) == -1);
    CHECK(params_find("ARC_LIM", 7) == -1); /* a prefix is not a name */
    CHECK(params_validate(&p) == -1);
    for (uint16_t k = 0; k < PARAM_COUNT; k++) {
        CHECK(strlen(params_def(k)->name) <= 16u);
    }
}

/* params_find's id_len is the length of the caller's buffer, which may be
 * longer than a name's 16 characters: a name terminated in a 64-byte field is
 * found, as in MAVLink's 16-byte param_id; a longer id starting with a name is
 * not that name. */
static void test_params_find_in_a_longer_buffer(void)
{
    for (uint16_t k = 0; k < PARAM_COUNT; k++) {
        char id[64];
        memset(id, 0, sizeof id);
        memcpy(id, params_def(k)->name, strlen(params_def(k)->name));
        CHECK(params_find(id, (uint16_t)sizeof id) == (int)k);
    }
    CHECK(params_find("POT2_OFS", 64) == PARAM_I_pot2_ofs);
    CHECK(params_find("POT2_OFS_AND_MORE", 17) == -1);
}

static void test_crab(void)
{
    params_t p;
    params_defaults(&p);
    control_t c;
    control_init(&c, &p);
    const float est[4] = {0, 0, 0, 0};
    drive_out_t out;
    joystick_t js = {-1.0f, 0.0f, 0.0f}; /* full left: alpha = +90 */
    drive_compute(&c.drive, &c.drive_cfg, &js, est, &out);
    for (int k = 0; k < 4; k++) {
        CHECK_NEAR(90.0, out.m[k].angle_rad / DEG, 1e-4);
        CHECK_NEAR(1.0, out.m[k].speed_frac, 1e-6);
    }
    js.x = 0.3f;
    js.y = 0.6f; /* speed max(|x|,|y|) */
    drive_compute(&c.drive, &c.drive_cfg, &js, est, &out);
    CHECK_NEAR(atan2(-0.3, 0.6) / (double)DEG, out.m[0].angle_rad / DEG, 1e-3);
    CHECK_NEAR(0.6, out.m[0].speed_frac, 1e-6);
    /* near centre: hold the last angle, no speed */
    js.x = 0.01f;
    js.y = -0.02f;
    drive_compute(&c.drive, &c.drive_cfg, &js, est, &out);
    CHECK_NEAR(atan2(-0.3, 0.6) / (double)DEG, out.m[2].angle_rad / DEG, 1e-3);
    CHECK_NEAR(0.0, out.m[2].speed_frac, 0.0);
    /* orientation 2 (front E): stick forward moves toward -y: direction -90 */
    p.orientation = 2.0f;
    control_apply_params(&c, &p);
    js.x = 0.0f;
    js.y = 1.0f;
    drive_compute(&c.drive, &c.drive_cfg, &js, est, &out);
    CHECK_NEAR(-90.0, out.m[0].angle_rad / DEG, 1e-4);
    CHECK_NEAR(1.0, out.m[0].speed_frac, 1e-6);
}

/* A failsafe freezes the setpoints; lowering ARC_LIM_DEG meanwhile must still
 * pull a held setpoint inside the new limit (and say so). */
static void test_frozen_setpoint_respects_a_lowered_limit(void)
{
    params_t p;
    params_defaults(&p);
    control_t c;
    control_init(&c, &p);
    control_in_t in = {{-1.0f, 0.0f, 0.0f}, {512, 512, 512, 512}, true, 0u,
                       {STEER_TEST_OFF, 0u, 0.0f, 0.0f}}; /* full left */
    control_out_t out;
    uint64_t now = 0;
    for (int i = 0; i < 3; i++, now += 5000) {
        control_step(&c, &p, &in, now, &out);
    }
    CHECK_NEAR(90.0, out.setpoint_rad[0] / DEG, 1e-3);
    in.inhibit = FLAG_LINK_LOSS; /* frozen from here */
    p.arc_lim_deg = 90.0f;
    control_step(&c, &p, &in, now, &out);
    CHECK_NEAR(90.0, out.setpoint_rad[0] / DEG, 1e-3);
    p.arc_lim_deg = 80.0f; /* below the params' floor: control clamps whatever it is given */
    control_apply_params(&c, &p);
    control_step(&c, &p, &in, now += 5000, &out);
    for (int k = 0; k < 4; k++) {
        CHECK(out.setpoint_rad[k] <= 80.0f * DEG + 1e-6f);
        CHECK_NEAR(0.0, out.drive_cmd[k], 0.0);
    }
    CHECK((out.flags & FLAG_ARC_LIMIT) != 0u);
    CHECK((out.flags & FLAG_LINK_LOSS) != 0u);
}

/* The steer test: one pivot to its angle (or open loop), the others limp,
 * drive 0, under the joystick link-loss failsafe; a pot fault stops it. */
static void test_steer_test(void)
{
    params_t p;
    params_defaults(&p);
    control_t c;
    control_init(&c, &p);
    control_in_t in = {{0.0f, 0.6f, 0.0f}, {512, 512, 512, 512}, true, FLAG_LINK_LOSS,
                       {STEER_TEST_ANGLE, 2u, 45.0f * DEG, 0.0f}};
    control_out_t out;
    uint64_t now = 0;
    for (int i = 0; i < 3; i++, now += 5000) {
        control_step(&c, &p, &in, now, &out);
    }
    CHECK_NEAR(45.0, out.setpoint_rad[2] / DEG, 1e-4);
    CHECK(out.steer_cmd[2] > 0.5f); /* 45 deg short: pushing counter-clockwise */
    for (int k = 0; k < 4; k++) {
        CHECK_NEAR(0.0, out.drive_cmd[k], 0.0);
        if (k != 2) {
            CHECK_NEAR(0.0, out.steer_cmd[k], 0.0);
            CHECK_NEAR(0.0, out.setpoint_rad[k] - out.estimate_rad[k], 0.0);
        }
    }
    CHECK((out.flags & FLAG_STEER_TEST) != 0u);
    in.test = (steer_test_t){STEER_TEST_OPEN, 0u, 0.0f, -0.3f};
    control_step(&c, &p, &in, now += 5000, &out);
    CHECK_NEAR(-0.3, out.steer_cmd[0], 1e-6);
    CHECK_NEAR(0.0, out.steer_cmd[2], 0.0);
    in.test.cmd = 7.0f; /* clamped to the motor's range */
    control_step(&c, &p, &in, now += 5000, &out);
    CHECK_NEAR(1.0, out.steer_cmd[0], 0.0);
    in.pot_counts[1] = 0; /* a pot fault: no test, every steering motor of a faulted pot off */
    control_step(&c, &p, &in, now += 5000, &out);
    CHECK((out.flags & FLAG_STEER_TEST) == 0u);
    CHECK_NEAR(0.0, out.steer_cmd[1], 0.0);
}

static void test_fastmath(void)
{
    double worst_atan = 0.0;
    for (int i = -400; i <= 400; i++) {
        for (int j = -400; j <= 400; j += 7) {
            const float y = (float)i * 0.01f;
            const float x = (float)j * 0.013f;
            if (i == 0 && j == 0) {
                continue;
            }
            const double e = fabs((double)fm_atan2f(y, x) - atan2((double)y, (double)x));
            worst_atan = e > worst_atan ? e : worst_atan;
        }
    }
    CHECK_NEAR(0.0, worst_atan, 2e-6);
    CHECK_NEAR(0.0, fm_atan2f(0.0f, 0.0f), 0.0);
    CHECK_NEAR(PIVOT_PI / 2, fm_atan2f(1.0f, 0.0f), 1e-6);
    double worst_cos = 0.0;
    for (int i = -1571; i <= 1571; i++) {
        const float x = (float)i * 0.001f;
        const double e = fabs((double)fm_cosf_small(x) - cos((double)x));
        worst_cos = e > worst_cos ? e : worst_cos;
    }
    CHECK_NEAR(0.0, worst_cos, 2e-6);
}

/* After a re-initialisation (control_init: boot, the end of a calibration) the filters
 * take the last valid reading at the first step, also on a step without a new pot
 * frame: the estimate is where the pivot is, not the reset's 0. */
static void test_estimate_after_init_needs_no_fresh_frame(void)
{
    params_t p;
    params_defaults(&p);
    control_t c;
    control_init(&c, &p);
    const uint16_t at30 = (uint16_t)lroundf(POT_CENTER_COUNTS - POT_COUNTS_PER_RAD * 30.0f * DEG);
    control_in_t in = {{0.0f, 0.0f, 0.0f}, {at30, at30, at30, at30}, false, 0u,
                       {STEER_TEST_OFF, 0u, 0.0f, 0.0f}};
    control_out_t out;
    control_step(&c, &p, &in, 5000, &out);
    for (int k = 0; k < 4; k++) {
        CHECK_NEAR(30.0, out.estimate_rad[k] / DEG, 0.3);
    }
}

int main(void)
{
    test_fastmath();
    test_arc_select();
    test_pid_limit();
    test_pot();
    test_pcf();
    test_params();
    test_params_find_in_a_longer_buffer();
    test_crab();
    test_frozen_setpoint_respects_a_lowered_limit();
    test_steer_test();
    test_estimate_after_init_needs_no_fresh_frame();
    return unit_report("test_core");
}
