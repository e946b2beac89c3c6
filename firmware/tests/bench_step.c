/*
 * bench_step.c - the control step in a loop, for bench/step_cost
 * (valgrind --tool=callgrind --toggle-collect=control_step counts it).
 *
 *   bench_step MODE STEERING ORIENTATION STEPS
 *
 * MODE 1..5 (crab, snake, auto, tank, swerve), STEERING 0 table,
 * 1 continuous, 2 direct trigonometry (the baseline, not a param value).
 * The stick sweeps x over [-1, 1] with y = 0.8 and r = 0.3; the pot counts
 * follow the setpoints of the previous step, so the drive is on (no
 * interlock) and every step does the full work. Prints the checksum of the
 * commands so the compiler cannot drop the loop.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "control.h"
#include "params.h"

static int arg(const char *s, int lo, int hi, const char *what)
{
    char *end = NULL;
    const long v = strtol(s, &end, 10);
    if (end == s || *end != '\0' || v < lo || v > hi) {
        fprintf(stderr, "bench_step: %s must be %d..%d, got '%s'\n", what, lo, hi, s);
        exit(2);
    }
    return (int)v;
}

int main(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: bench_step MODE(1-5) STEERING(0-2) ORIENTATION(1-4) STEPS\n");
        return 2;
    }
    const int mode = arg(argv[1], 1, 5, "MODE");
    const int steering = arg(argv[2], 0, 2, "STEERING");
    const int orientation = arg(argv[3], 1, 4, "ORIENTATION");
    const int steps = arg(argv[4], 1, 10000000, "STEPS");

    params_t p;
    params_defaults(&p);
    p.drive_mode = (float)mode;
    p.orientation = (float)orientation;
    p.steering = (float)(steering > 1 ? 0 : steering);
    static control_t ctl;
    control_init(&ctl, &p);
    ctl.drive_cfg.steering = (uint8_t)steering; /* the baseline has no param value */

    control_in_t in;
    memset(&in, 0, sizeof in);
    in.pots_fresh = true;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        in.pot_counts[k] = 512u;
    }
    control_out_t out;
    double sum = 0.0;
    for (int i = 0; i < steps; i++) {
        in.js.x = -1.0f + 2.0f * (float)(i % 1000) / 999.0f;
        in.js.y = 0.8f;
        in.js.r = 0.3f;
        control_step(&ctl, &p, &in, (uint64_t)i * 5000u, &out);
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            const float c = POT_CENTER_COUNTS - POT_COUNTS_PER_RAD * out.setpoint_rad[k];
            in.pot_counts[k] = (uint16_t)(c + 0.5f);
            sum += (double)out.drive_cmd[k] + (double)out.steer_cmd[k];
        }
    }
    printf("bench_step: mode %d steering %d orientation %d steps %d checksum %.6f\n", mode,
           steering, orientation, steps, sum);
    return 0;
}
