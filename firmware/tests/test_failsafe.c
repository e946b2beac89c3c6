/* test_failsafe.c - each failsafe engages and recovers at the stated times
 * (defaults: FS_LINK_MS 250, FS_CAN_MS 50, FS_GCS_MS 3000, STALL_MS 500,
 * STALL_CMD 0.5), with its event once; pot faults through the control step;
 * and a CAN frame the HAL refuses is counted in PIVOT_COUNTERS. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "app.h"
#include "control.h"
#include "failsafe.h"
#include "hal_stub.h"
#include "mav.h"
#include "unit.h"

#define MS 1000u

static params_t g_p;

/* The sticks of each input; x only (y = r = 0). */
static joystick_t g_js[32];
static unsigned g_js_n;

static failsafe_in_t fresh(bool manual, bool pots, bool gcs, float x)
{
    joystick_t *js = &g_js[g_js_n++ % 32u];
    memset(js, 0, sizeof *js);
    js->x = x;
    const failsafe_in_t in = {manual, manual && failsafe_sticks_near_zero(js), pots, gcs, js};
    return in;
}

/* Nothing seen yet: the link, CAN and GCS failsafes and the boot wait are all
 * on, no events. */
static void test_boot(void)
{
    failsafe_state_t s;
    failsafe_init(&s);
    uint32_t ev = 99u;
    const failsafe_in_t none = fresh(false, false, false, 0.0f);
    const uint32_t f = failsafe_update(&s, &g_p, &none, 0u, &ev);
    CHECK(f == (FLAG_BOOT_WAIT | FLAG_LINK_LOSS | FLAG_CAN_LOSS | FLAG_GCS_LOST));
    CHECK(ev == 0u);
}

/* No lurch at boot: with the stick held at 0.7 from the first MANUAL_CONTROL on,
 * FLAG_BOOT_WAIT stays (no link loss: the link is fresh) until one arrives with
 * every axis within 0.05; then it is gone for good (0.7 again drives), told
 * once. Sticks at zero before any MANUAL_CONTROL (nothing received) do not count,
 * nor does an axis other than x held (0.06 on r). A neutral message replaced by a
 * held one before the step still counts (the arrival, not the sticks at the step). */
static void test_boot_wait_until_neutral(void)
{
    failsafe_state_t s;
    failsafe_init(&s);
    uint32_t ev = 0u;
    const failsafe_in_t silent = fresh(false, true, true, 0.0f);
    CHECK((failsafe_update(&s, &g_p, &silent, 0u, &ev) & FLAG_BOOT_WAIT) != 0u);
    const failsafe_in_t held = fresh(true, true, true, 0.7f);
    for (uint32_t i = 1u; i <= 100u; i++) {
        const uint32_t f = failsafe_update(&s, &g_p, &held, i * 5u * MS, &ev);
        CHECK(f == FLAG_BOOT_WAIT);
        CHECK(ev == 0u);
    }
    joystick_t twist = {0.0f, 0.0f, 0.06f};
    const failsafe_in_t r_held = {true, failsafe_sticks_near_zero(&twist), true, true, &twist};
    CHECK(failsafe_update(&s, &g_p, &r_held, 505u * MS, &ev) == FLAG_BOOT_WAIT);
    /* a neutral message arrived, then a held one replaced the sticks before the step */
    const failsafe_in_t was_neutral = {true, true, true, true, held.js};
    CHECK(failsafe_update(&s, &g_p, &was_neutral, 510u * MS, &ev) == 0u);
    CHECK(ev == FS_EV_BOOT_CLEAR);
    CHECK(failsafe_update(&s, &g_p, &held, 515u * MS, &ev) == 0u);
    CHECK(ev == 0u);
    /* a link loss afterwards is the throttle wait's, never the boot wait again */
    const failsafe_in_t pots = fresh(false, true, true, 0.7f);
    CHECK((failsafe_update(&s, &g_p, &pots, 800u * MS, &ev) & FLAG_LINK_LOSS) != 0u);
    const uint32_t f = failsafe_update(&s, &g_p, &held, 805u * MS, &ev);
    CHECK((f & FLAG_THROTTLE_WAIT) != 0u);
    CHECK((f & FLAG_BOOT_WAIT) == 0u);
    /* a new boot (init, as after a restart or a brown-out) waits again */
    failsafe_init(&s);
    CHECK((failsafe_update(&s, &g_p, &held, 810u * MS, &ev) & FLAG_BOOT_WAIT) != 0u);
}

/* The control step under FLAG_BOOT_WAIT: the stick held at 0.7 forward with a
 * pivot 0.15 rad off (the PID would push): every steer and drive command is
 * exactly 0 and the setpoints sit where the pivots are; once the flag goes, the
 * stick drives. */
static void test_boot_wait_zeroes_every_motor(void)
{
    control_t c;
    control_init(&c, &g_p);
    control_in_t in;
    memset(&in, 0, sizeof in);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        in.pot_counts[k] = 512u;
    }
    in.pot_counts[2] = 512u + 30u; /* ~0.15 rad off centre */
    in.pots_fresh = true;
    in.js.y = 0.7f;
    in.inhibit = FLAG_BOOT_WAIT;
    control_out_t out;
    for (uint32_t i = 0; i < 40u; i++) {
        control_step(&c, &g_p, &in, (uint64_t)i * 5u * MS, &out);
        CHECK((out.flags & FLAG_BOOT_WAIT) != 0u);
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            CHECK_NEAR(0.0, out.steer_cmd[k], 0.0);
            CHECK_NEAR(0.0, out.drive_cmd[k], 0.0);
            CHECK_NEAR(out.estimate_rad[k], out.setpoint_rad[k], 1e-6);
        }
    }
    in.inhibit = 0u;
    bool steered = false;
    bool drove = false;
    for (uint32_t i = 40u; i < 400u; i++) {
        control_step(&c, &g_p, &in, (uint64_t)i * 5u * MS, &out);
        steered = steered || fabsf(out.steer_cmd[2]) > 0.0f;
        drove = drove || fabsf(out.drive_cmd[0]) > 0.0f;
    }
    CHECK(steered);
    CHECK(drove);
}

/* Link loss after 250 ms without MANUAL_CONTROL (251 ms: lost; 250 ms: not
 * yet); back with the stick at 0.3: throttle wait until |x| <= 0.05. */
static void test_link_loss_and_throttle_wait(void)
{
    failsafe_state_t s;
    failsafe_init(&s);
    uint32_t ev = 0u;
    const failsafe_in_t zero = fresh(true, true, true, 0.0f); /* past the boot wait */
    (void)failsafe_update(&s, &g_p, &zero, 0u, &ev);
    const failsafe_in_t joy = fresh(true, true, true, 0.3f);
    CHECK((failsafe_update(&s, &g_p, &joy, 0u, &ev) & FLAG_LINK_LOSS) == 0u);
    const failsafe_in_t pots = fresh(false, true, true, 0.3f);
    CHECK((failsafe_update(&s, &g_p, &pots, 250u * MS, &ev) & FLAG_LINK_LOSS) == 0u);
    CHECK(ev == 0u);
    uint32_t f = failsafe_update(&s, &g_p, &pots, 251u * MS, &ev);
    CHECK((f & FLAG_LINK_LOSS) != 0u);
    CHECK(ev == FS_EV_LINK_LOST);
    f = failsafe_update(&s, &g_p, &pots, 260u * MS, &ev);
    CHECK((f & FLAG_LINK_LOSS) != 0u);
    CHECK(ev == 0u); /* told once */
    /* back, stick still at 0.3: no drive yet */
    f = failsafe_update(&s, &g_p, &joy, 300u * MS, &ev);
    CHECK((f & FLAG_LINK_LOSS) == 0u);
    CHECK((f & FLAG_THROTTLE_WAIT) != 0u);
    CHECK(ev == 0u);
    const failsafe_in_t near = fresh(true, true, true, 0.05f);
    f = failsafe_update(&s, &g_p, &near, 305u * MS, &ev);
    CHECK((f & (FLAG_THROTTLE_WAIT | FLAG_LINK_LOSS)) == 0u);
    CHECK(ev == FS_EV_LINK_BACK);
}

/* CAN loss 50 ms after the last pot frame (51 ms: on), off with the next frame. */
static void test_can_loss(void)
{
    failsafe_state_t s;
    failsafe_init(&s);
    uint32_t ev = 0u;
    const failsafe_in_t pots = fresh(true, true, true, 0.0f);
    const failsafe_in_t joy = fresh(true, false, true, 0.0f);
    CHECK((failsafe_update(&s, &g_p, &pots, 1000u * MS, &ev) & FLAG_CAN_LOSS) == 0u);
    CHECK((failsafe_update(&s, &g_p, &joy, 1050u * MS, &ev) & FLAG_CAN_LOSS) == 0u);
    CHECK((failsafe_update(&s, &g_p, &joy, 1051u * MS, &ev) & FLAG_CAN_LOSS) != 0u);
    CHECK((failsafe_update(&s, &g_p, &pots, 1060u * MS, &ev) & FLAG_CAN_LOSS) == 0u);
    CHECK(ev == 0u); /* the app tells CAN loss from the flag's rising edge */
}

/* GCS lost 3000 ms after the last heartbeat (3001 ms), once; back on the next. */
static void test_gcs_loss(void)
{
    failsafe_state_t s;
    failsafe_init(&s);
    uint32_t ev = 0u;
    const failsafe_in_t hb = fresh(true, true, true, 0.0f);
    const failsafe_in_t no_hb = fresh(true, true, false, 0.0f);
    CHECK((failsafe_update(&s, &g_p, &hb, 0u, &ev) & FLAG_GCS_LOST) == 0u);
    CHECK((failsafe_update(&s, &g_p, &no_hb, 3000u * MS, &ev) & FLAG_GCS_LOST) == 0u);
    uint32_t f = failsafe_update(&s, &g_p, &no_hb, 3001u * MS, &ev);
    CHECK((f & FLAG_GCS_LOST) != 0u);
    CHECK(ev == FS_EV_GCS_LOST);
    CHECK((f & (FLAG_LINK_LOSS | FLAG_CAN_LOSS)) == 0u); /* it stops nothing */
    (void)failsafe_update(&s, &g_p, &no_hb, 3010u * MS, &ev);
    CHECK(ev == 0u);
    f = failsafe_update(&s, &g_p, &hb, 3020u * MS, &ev);
    CHECK((f & FLAG_GCS_LOST) == 0u);
}

/* A pivot pushed at |steer| 0.6 that stays put stalls 500 ms after the watch
 * starts; one that moves 3 degrees restarts the window; clear releases it.
 * The time rule alone: KF_U_RATE = 0 turns the travel rule off. */
static void test_stall(void)
{
    failsafe_state_t s;
    failsafe_init(&s);
    uint32_t ev = 0u;
    params_t p = g_p;
    p.kf_u_rate = 0.0f;
    const uint16_t pots[PIVOT_WHEELS] = {512u, 512u, 512u, 512u};
    const float push[PIVOT_WHEELS] = {0.6f, 0.0f, 0.4f, -0.6f};
    failsafe_watch_stalls(&s, &p, pots, push, 0u, &ev); /* the window starts */
    CHECK(ev == 0u);
    failsafe_watch_stalls(&s, &p, pots, push, 499u * MS, &ev);
    CHECK(ev == 0u);
    failsafe_watch_stalls(&s, &p, pots, push, 500u * MS, &ev);
    CHECK(ev == (FS_EV_STALL(0) | FS_EV_STALL(3))); /* 0.4 < STALL_CMD: wheel 3 is not pushed */
    const failsafe_in_t in = fresh(true, true, true, 0.0f);
    uint32_t f = failsafe_update(&s, &p, &in, 505u * MS, &ev);
    CHECK((f & FLAG_STALL_ANY) == (FLAG_STALL(0) | FLAG_STALL(3)));
    failsafe_watch_stalls(&s, &p, pots, push, 2000u * MS, &ev);
    CHECK(ev == 0u); /* latched, told once */

    /* moving: 12 counts (3.2 degrees) every 400 ms never stalls */
    failsafe_clear_stalls(&s);
    f = failsafe_update(&s, &p, &in, 2005u * MS, &ev);
    CHECK((f & FLAG_STALL_ANY) == 0u);
    uint16_t moving[PIVOT_WHEELS] = {512u, 512u, 512u, 512u};
    uint32_t all = 0u;
    for (uint32_t t = 0; t <= 2000u; t += 400u) {
        moving[0] = (uint16_t)(512u - 12u * (t / 400u));
        failsafe_watch_stalls(&s, &p, moving, push, (3000u + t) * MS, &ev);
        all |= ev;
    }
    CHECK((all & FS_EV_STALL(0)) == 0u);
    CHECK((all & FS_EV_STALL(3)) != 0u); /* wheel 4 stayed put */
}

/* The travel rule (defaults: KF_U_RATE 12 rad/s, ARC_LIM_DEG 130 + 3 deg
 * overrun, steps of 5 ms): a pot stuck at the centre under a full push stalls
 * when the commanded travel, with the command of this step, reaches 133 deg =
 * 2.3213 rad: n + 1 = 2.3213 / (12 * 0.005) = 38.7 -> 39 steps, at step 38;
 * stuck at 99.94 deg (count 133: (512 - 133) / 217.29 = 1.7442 rad) pushed
 * outward at 0.5 it has 0.5771 rad to go: n + 1 = 0.5771 / 0.03 = 19.2 -> 20,
 * step 19; pushed inward it has 233 deg and the time rule wins (step 100).
 * A command dipping below STALL_CMD restarts the time window, not the travel;
 * the pot moving 2 degrees restarts both. */
static void test_stall_travel(void)
{
    failsafe_state_t s;
    failsafe_init(&s);
    uint32_t ev = 0u;
    uint32_t first[PIVOT_WHEELS] = {0u, 0u, 0u, 0u};
    const uint16_t pots[PIVOT_WHEELS] = {512u, 133u, 133u, 512u};
    const float push[PIVOT_WHEELS] = {1.0f, 0.5f, -0.5f, 0.0f};
    for (uint32_t n = 0; n <= 110u; n++) {
        failsafe_watch_stalls(&s, &g_p, pots, push, n * 5u * MS, &ev);
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            if ((ev & FS_EV_STALL(k)) != 0u && first[k] == 0u) {
                first[k] = n;
            }
        }
    }
    CHECK(first[0] == 38u);
    CHECK(first[1] == 19u);
    CHECK(first[2] == 100u); /* 500 ms: STALL_MS */
    CHECK(first[3] == 0u);   /* not pushed */

    /* a push that dips to 0.3 (below STALL_CMD) every other step: the time
     * window restarts at each dip, the travel pauses: 0.06 rad per two steps,
     * 2.28 rad after step 76 plus its 0.06 going out >= 2.3213 */
    failsafe_init(&s);
    first[0] = 0u;
    for (uint32_t n = 0; n <= 110u; n++) {
        const float dip[PIVOT_WHEELS] = {(n % 2u) != 0u ? 0.3f : 1.0f, 0.0f, 0.0f, 0.0f};
        failsafe_watch_stalls(&s, &g_p, pots, dip, n * 5u * MS, &ev);
        if ((ev & FS_EV_STALL(0)) != 0u && first[0] == 0u) {
            first[0] = n;
        }
    }
    CHECK(first[0] == 76u);
    /* the pot moving 2+ degrees each step never stalls, even pushed full */
    failsafe_init(&s);
    uint32_t any = 0u;
    for (uint32_t n = 0; n <= 110u; n++) {
        const uint16_t moving[PIVOT_WHEELS] = {(uint16_t)(512u - 8u * (n % 40u)), 512u, 512u,
                                              512u};
        failsafe_watch_stalls(&s, &g_p, moving, push, n * 5u * MS, &ev);
        any |= ev & FS_EV_STALL(0);
    }
    CHECK(any == 0u);
}

/* Pot fault: a reading above POT_MAX (1019) raises FLAG_POT_FAULT(k) in the
 * control step and freezes the setpoints; back in band it clears. */
static void test_pot_fault(void)
{
    control_t c;
    control_init(&c, &g_p);
    control_in_t in;
    memset(&in, 0, sizeof in);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        in.pot_counts[k] = 512u;
    }
    in.pots_fresh = true;
    control_out_t out;
    control_step(&c, &g_p, &in, 0u, &out);
    CHECK((out.flags & FLAG_POT_FAULT_ANY) == 0u);
    in.pot_counts[1] = 1020u;
    control_step(&c, &g_p, &in, 5u * MS, &out);
    CHECK((out.flags & FLAG_POT_FAULT_ANY) == FLAG_POT_FAULT(1));
    CHECK_NEAR(0.0, out.drive_cmd[1], 0.0);
    in.pot_counts[1] = 1019u;
    control_step(&c, &g_p, &in, 10u * MS, &out);
    CHECK((out.flags & FLAG_POT_FAULT_ANY) == 0u);
}

/* The app end to end: a CAN command the HAL refuses (the stub's queue of 256
 * frames full, as a bxCAN with every mailbox busy) is counted, and the count
 * goes out in PIVOT_COUNTERS.can_tx_dropped. */
static void test_can_tx_dropped_counted(void)
{
    static app_t app;
    stub_reset();
    app_init(&app, 200);
    const uint32_t steps = 130u; /* 2 frames a step: 128 fill the stub */
    for (uint32_t i = 0; i < steps; i++) {
        app_step(&app, (uint64_t)i * 5000u);
    }
    CHECK(g_stub_can_count == 256u);
    CHECK(app.counters.can_tx_dropped == 2u * (steps - 128u));
    app_count_can_tx_dropped(&app, 3u); /* the port's own drops add up */
    CHECK(app.counters.can_tx_dropped == 2u * (steps - 128u) + 3u);

    /* the counters message on the wire: request it and decode the stub's bytes */
    g_stub_mav_len = 0;
    app_step(&app, 1000u * MS); /* due at 1 s */
    mavlink_status_t st;
    memset(&st, 0, sizeof st);
    mavlink_message_t rx, msg;
    memset(&rx, 0, sizeof rx);
    bool found = false;
    uint32_t dropped = 0u;
    for (size_t i = 0; i < g_stub_mav_len; i++) {
        mavlink_status_t r;
        if (mavlink_frame_char_buffer(&rx, &st, g_stub_mav[i], &msg, &r) == MAVLINK_FRAMING_OK &&
            msg.msgid == MAVLINK_MSG_ID_PIVOT_COUNTERS) {
            found = true;
            dropped = mavlink_msg_pivot_counters_get_can_tx_dropped(&msg);
        }
    }
    CHECK(found);
    CHECK(dropped == 2u * (steps - 128u) + 3u + 2u); /* and this step's two */
}

int main(void)
{
    params_defaults(&g_p);
    test_boot();
    test_boot_wait_until_neutral();
    test_boot_wait_zeroes_every_motor();
    test_link_loss_and_throttle_wait();
    test_can_loss();
    test_gcs_loss();
    test_stall();
    test_stall_travel();
    test_pot_fault();
    test_can_tx_dropped_counted();
    return unit_report("test_failsafe");
}
