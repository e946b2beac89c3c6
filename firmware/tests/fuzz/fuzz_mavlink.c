/* fuzz_mavlink.c - libFuzzer target: the firmware's MAVLink input path.
 * Input: byte 0 picks the channel, the rest is the byte stream; a control step
 * runs every 64 bytes and at the end, with the invariants checked. */
#include <stddef.h>
#include <stdint.h>

#include "fuzz_common.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static app_t app;
    app_init(&app, 200);
    stub_reset();
    if (size == 0u) {
        return 0;
    }
    const uint8_t chan = (uint8_t)(data[0] % APP_MAV_CHANNELS);
    uint64_t t = 0;
    for (size_t i = 1; i < size; i++) {
        app_on_mavlink_byte(&app, chan, data[i]);
        if ((i & 63u) == 0u) {
            const uint8_t pots[8] = {0, 2, 0, 2, 0, 2, 0, 2}; /* 512 each, LE */
            app_on_can_frame(&app, 0x110, pots, 8);
            app_step(&app, t);
            t += 5000u;
            fuzz_check_outputs(&app);
            stub_reset();
        }
    }
    app_step(&app, t);
    fuzz_check_outputs(&app);
    return 0;
}
