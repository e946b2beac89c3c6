/* fuzz_can.c - libFuzzer target: the CAN byte link (PCF framing) and the
 * firmware's CAN frame handler, with control steps between frames. */
#include <stddef.h>
#include <stdint.h>

#include "fuzz_common.h"
#include "pcf.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static app_t app;
    app_init(&app, 200);
    stub_reset();
    pcf_decoder_t d;
    pcf_decoder_init(&d);
    uint64_t t = 0;
    for (size_t i = 0; i < size; i++) {
        pcf_frame_t f;
        if (pcf_feed(&d, data[i], &f) == 1) {
            app_on_can_frame(&app, f.id, f.data, f.dlc);
            if (app_tick_pending(&app)) {
                app_step(&app, app_tick_time_us(&app));
                fuzz_check_outputs(&app);
                stub_reset();
            }
        }
        /* also the handler with raw id/dlc taken from the input, any length */
        if (i + 3u < size && (data[i] & 0x0Fu) == 0x0Fu) {
            const uint16_t id = (uint16_t)(((unsigned)data[i + 1] << 8 | data[i + 2]) & 0x7FFu);
            const uint8_t dlc = (uint8_t)(data[i + 3] % 9u);
            if (i + 4u + dlc <= size) {
                app_on_can_frame(&app, id, &data[i + 4], dlc);
            }
        }
    }
    app_step(&app, t + 5000u);
    fuzz_check_outputs(&app);
    return 0;
}
