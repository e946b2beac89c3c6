/* test_storage.c - two-slot parameter storage: layout, CRC, slot choice,
 * and power cuts at every byte of a save (old set or new set, never a mix). */
#include <stdint.h>
#include <string.h>

#include "app.h"
#include "hal_stub.h"
#include "storage.h"
#include "unit.h"

/* ---- a storage device with a power cut after `budget` bytes ------------ */

static uint8_t g_mem[HAL_STORAGE_SLOTS][HAL_STORAGE_SLOT_SIZE];
static long g_budget = -1;  /* bytes that may still be erased/programmed; < 0: no cut */
static int g_garbage = 0;   /* the byte at the cut is left half-programmed */
static int g_read_fails = 0;
static int g_write_drops = 0; /* writes report success but program nothing */

static int t_read(uint32_t slot, uint32_t offset, void *buf, size_t len)
{
    if (g_read_fails || slot >= HAL_STORAGE_SLOTS || offset + len > HAL_STORAGE_SLOT_SIZE) {
        return HAL_EIO;
    }
    memcpy(buf, &g_mem[slot][offset], len);
    return HAL_OK;
}

static int program(uint32_t slot, uint32_t offset, const uint8_t *src, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || offset + len > HAL_STORAGE_SLOT_SIZE) {
        return HAL_ERANGE;
    }
    for (size_t i = 0; i < len; i++) {
        if (g_budget == 0) {
            if (g_garbage) {
                g_mem[slot][offset + i] = (uint8_t)(src[i] ^ 0x5Au);
            }
            return HAL_EIO; /* power gone: nothing more is written */
        }
        if (g_budget > 0) {
            g_budget--;
        }
        if (!g_write_drops) {
            g_mem[slot][offset + i] = src[i];
        }
    }
    return HAL_OK;
}

static int t_erase(uint32_t slot)
{
    static uint8_t ff[HAL_STORAGE_SLOT_SIZE];
    memset(ff, 0xFF, sizeof ff);
    return program(slot, 0, ff, sizeof ff);
}

static int t_write(uint32_t slot, uint32_t offset, const void *buf, size_t len)
{
    return program(slot, offset, (const uint8_t *)buf, len);
}

static const storage_io_t k_io = {t_read, t_erase, t_write};

static void dev_reset(void)
{
    memset(g_mem, 0xFF, sizeof g_mem);
    g_budget = -1;
    g_garbage = 0;
    g_read_fails = 0;
    g_write_drops = 0;
}

/* A set differing from the defaults in every value (all within bounds). */
static void other_set(params_t *p)
{
    params_defaults(p);
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        const param_def_t *d = params_def(i);
        const float v = (d->def < d->max) ? d->max : d->min;
        CHECK(params_set(p, i, v) == 0);
    }
}

static int same(const params_t *a, const params_t *b)
{
    return memcmp(a, b, sizeof *a) == 0;
}

static void test_crc(void)
{
    CHECK(storage_crc32(0, "123456789", 9) == 0xCBF43926u);
    /* continuing a CRC equals one pass */
    CHECK(storage_crc32(storage_crc32(0, "1234", 4), "56789", 5) == 0xCBF43926u);
    CHECK(storage_crc32(0, "", 0) == 0u);
}

static void test_empty(void)
{
    dev_reset();
    params_t p;
    other_set(&p);
    storage_state_t st;
    int bad = 7;
    CHECK(storage_load(&k_io, &p, &st, &bad) == STORAGE_EEMPTY);
    params_t d;
    params_defaults(&d);
    CHECK(same(&p, &d));
    CHECK(!st.valid);
    CHECK(st.slots_valid == 0u);
    CHECK(bad == -1);
}

static void test_roundtrip_and_alternation(void)
{
    dev_reset();
    params_t a, b, got;
    params_defaults(&a);
    other_set(&b);
    storage_state_t st;
    (void)storage_load(&k_io, &got, &st, NULL);

    CHECK(storage_save(&k_io, &a, &st) == STORAGE_OK);
    CHECK(st.valid && st.slot == 0u && st.seq == 1u);
    CHECK(storage_save(&k_io, &b, &st) == STORAGE_OK);
    CHECK(st.slot == 1u && st.seq == 2u);

    storage_state_t st2;
    CHECK(storage_load(&k_io, &got, &st2, NULL) == STORAGE_OK);
    CHECK(same(&got, &b));
    CHECK(st2.slot == 1u && st2.seq == 2u && st2.slots_valid == 3u);

    /* the third save overwrites the older slot (0), keeps slot 1 */
    CHECK(storage_save(&k_io, &a, &st2) == STORAGE_OK);
    CHECK(st2.slot == 0u && st2.seq == 3u);
    CHECK(storage_load(&k_io, &got, &st, NULL) == STORAGE_OK);
    CHECK(same(&got, &a));

    /* layout: magic at 0, version, count, seq little-endian */
    CHECK(g_mem[0][0] == 'P' && g_mem[0][1] == 'V' && g_mem[0][2] == 'P' && g_mem[0][3] == 'M');
    CHECK(g_mem[0][4] == STORAGE_VERSION && g_mem[0][5] == 0u);
    CHECK(g_mem[0][6] == (uint8_t)PARAM_COUNT);
    CHECK(g_mem[0][8] == 3u && g_mem[1][8] == 2u);
    float v0;
    memcpy(&v0, &g_mem[0][STORAGE_HEADER_SIZE], sizeof v0);
    CHECK_NEAR(params_get(&a, 0), v0, 0.0);
}

static void test_corruption_falls_back(void)
{
    dev_reset();
    params_t a, b, got, d;
    params_defaults(&a);
    params_defaults(&d);
    other_set(&b);
    storage_state_t st;
    (void)storage_load(&k_io, &got, &st, NULL);
    CHECK(storage_save(&k_io, &a, &st) == STORAGE_OK); /* slot 0 */
    CHECK(storage_save(&k_io, &b, &st) == STORAGE_OK); /* slot 1, newest */

    /* every single flipped bit in the newest slot's used bytes -> the old set */
    const size_t used = STORAGE_HEADER_SIZE + 4u * PARAM_COUNT;
    int ok = 1;
    for (size_t i = 0; i < used; i++) {
        for (int bit = 0; bit < 8; bit++) {
            g_mem[1][i] ^= (uint8_t)(1u << bit);
            const int rc = storage_load(&k_io, &got, &st, NULL);
            if (rc != STORAGE_OK || !same(&got, &a) || st.slot != 0u || st.slots_valid != 1u) {
                ok = 0;
            }
            g_mem[1][i] ^= (uint8_t)(1u << bit);
        }
    }
    CHECK(ok);

    /* both corrupt -> defaults, EEMPTY */
    g_mem[0][STORAGE_HEADER_SIZE + 3] ^= 0x01u;
    g_mem[1][STORAGE_HEADER_SIZE + 3] ^= 0x01u;
    CHECK(storage_load(&k_io, &got, &st, NULL) == STORAGE_EEMPTY);
    CHECK(same(&got, &d));
    CHECK(!st.valid);
}

static void test_seq_wraps(void)
{
    dev_reset();
    params_t a, b, got;
    params_defaults(&a);
    other_set(&b);
    storage_state_t st = {true, 1u, 0xFFFFFFFEu, 2u};
    CHECK(storage_save(&k_io, &a, &st) == STORAGE_OK);
    CHECK(st.slot == 0u && st.seq == 0xFFFFFFFFu);
    CHECK(storage_save(&k_io, &b, &st) == STORAGE_OK);
    CHECK(st.slot == 1u && st.seq == 0u);
    CHECK(storage_load(&k_io, &got, &st, NULL) == STORAGE_OK);
    CHECK(same(&got, &b)); /* seq 0 is newer than 0xFFFFFFFF */
    CHECK(st.slot == 1u);
}

/* Re-seal slot s after the test edited its header or values. */
static void reseal(uint32_t s, uint16_t count)
{
    uint32_t crc = storage_crc32(0, &g_mem[s][4], 12u);
    crc = storage_crc32(crc, &g_mem[s][STORAGE_HEADER_SIZE], 4u * (size_t)count);
    for (int i = 0; i < 4; i++) {
        g_mem[s][16 + i] = (uint8_t)((crc >> (8 * i)) & 0xFFu);
    }
}

static void test_other_table_and_bad_values(void)
{
    params_t b, got, d;
    params_defaults(&d);
    other_set(&b);
    storage_state_t st;

    /* another table id (a firmware with other params) -> defaults, ETABLE */
    dev_reset();
    (void)storage_load(&k_io, &got, &st, NULL);
    CHECK(storage_save(&k_io, &b, &st) == STORAGE_OK);
    g_mem[0][12] ^= 0xFFu;
    reseal(0, PARAM_COUNT);
    CHECK(storage_load(&k_io, &got, &st, NULL) == STORAGE_ETABLE);
    CHECK(same(&got, &d));
    CHECK(st.valid && st.slot == 0u); /* the next save must not overwrite it... */
    CHECK(storage_save(&k_io, &b, &st) == STORAGE_OK);
    CHECK(st.slot == 1u); /* ...and goes to the other slot */

    /* another count -> ETABLE */
    dev_reset();
    (void)storage_load(&k_io, &got, &st, NULL);
    CHECK(storage_save(&k_io, &b, &st) == STORAGE_OK);
    g_mem[0][6] = (uint8_t)(PARAM_COUNT - 1u);
    reseal(0, (uint16_t)(PARAM_COUNT - 1u));
    CHECK(storage_load(&k_io, &got, &st, NULL) == STORAGE_ETABLE);
    CHECK(same(&got, &d));

    /* a sealed NaN and an out-of-range value -> those two default, rest loaded */
    dev_reset();
    (void)storage_load(&k_io, &got, &st, NULL);
    CHECK(storage_save(&k_io, &b, &st) == STORAGE_OK);
    const uint32_t nan_bits = 0x7FC00000u;
    memcpy(&g_mem[0][STORAGE_HEADER_SIZE + 4u * 2u], &nan_bits, 4);
    const float huge = 1e9f;
    memcpy(&g_mem[0][STORAGE_HEADER_SIZE + 4u * 5u], &huge, 4);
    reseal(0, PARAM_COUNT);
    int bad = -1;
    CHECK(storage_load(&k_io, &got, &st, &bad) == STORAGE_EVALUE);
    CHECK(bad == 2);
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        const float want = (i == 2u || i == 5u) ? params_def(i)->def : params_get(&b, i);
        CHECK_NEAR(want, params_get(&got, i), 0.0);
    }
}

static void test_device_errors(void)
{
    params_t a, got;
    params_defaults(&a);
    storage_state_t st;
    dev_reset();
    (void)storage_load(&k_io, &got, &st, NULL);
    CHECK(storage_save(&k_io, &a, &st) == STORAGE_OK);
    const storage_state_t before = st;

    g_read_fails = 1;
    CHECK(storage_load(&k_io, &got, &st, NULL) == STORAGE_EIO);
    g_read_fails = 0;

    st = before;
    g_write_drops = 1; /* the device says ok but keeps nothing */
    CHECK(storage_save(&k_io, &a, &st) == STORAGE_EVERIFY);
    CHECK(st.slot == before.slot && st.seq == before.seq); /* unchanged on error */
    g_write_drops = 0;

    g_budget = 10;
    CHECK(storage_save(&k_io, &a, &st) == STORAGE_EIO);
    CHECK(st.slot == before.slot && st.seq == before.seq);
}

/* Power cut after every byte of a save, clean and with a half-programmed
 * byte: the load finds exactly the old or exactly the new set. A completed
 * save (the device returned OK) must be found. Then the next save (after the
 * load that follows the reboot) is cut too, at a stride. */
static void test_power_cut_everywhere(void)
{
    params_t olds[2], neu, newer, got;
    params_defaults(&olds[0]);
    other_set(&olds[1]);
    /* a third set, again different in every value from both */
    params_defaults(&neu);
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        const param_def_t *d = params_def(i);
        float v = 0.5f * (d->min + d->max);
        if (d->kind == PARAM_INT) {
            v = (float)(int32_t)v;
        }
        const float a0 = params_get(&olds[0], i), a1 = params_get(&olds[1], i);
        if (!(v < a0 || v > a0) || !(v < a1 || v > a1)) {
            v = d->min + 0.25f * (d->max - d->min);
            if (d->kind == PARAM_INT) {
                v = (float)(int32_t)v;
            }
        }
        (void)params_set(&neu, i, v);
    }
    newer = olds[0];

    const long total = (long)HAL_STORAGE_SLOT_SIZE + STORAGE_HEADER_SIZE + 4L * PARAM_COUNT;
    long cuts = 0, found_old = 0, found_new = 0, bad = 0;
    for (int garbage = 0; garbage <= 1; garbage++) {
        for (long cut = 0; cut <= total; cut++) {
            /* storage holds olds[0] (older, slot 0) and olds[1] (newest, slot 1) */
            dev_reset();
            storage_state_t st;
            (void)storage_load(&k_io, &got, &st, NULL);
            (void)storage_save(&k_io, &olds[0], &st);
            (void)storage_save(&k_io, &olds[1], &st);

            g_budget = cut;
            g_garbage = garbage;
            const int rc = storage_save(&k_io, &neu, &st);
            g_budget = -1;
            cuts++;
            storage_state_t st2;
            const int lrc = storage_load(&k_io, &got, &st2, NULL);
            if (lrc != STORAGE_OK) {
                bad++;
            } else if (same(&got, &neu)) {
                found_new++;
            } else if (same(&got, &olds[1])) {
                found_old++;
                if (rc == STORAGE_OK) {
                    bad++; /* a completed save was lost */
                }
            } else {
                bad++; /* a mix, or the set before the old one */
            }
            if (cut < total && rc == STORAGE_OK) {
                bad++; /* the cut must be reported */
            }

            /* the reboot then saves again; cut that one too (strided) */
            if (cut % 53 == 0) {
                const params_t *had = same(&got, &neu) ? &neu : &olds[1];
                for (long cut2 = 0; cut2 <= total; cut2 += 41) {
                    static uint8_t snap[HAL_STORAGE_SLOTS][HAL_STORAGE_SLOT_SIZE];
                    memcpy(snap, g_mem, sizeof snap);
                    storage_state_t st3 = st2;
                    g_budget = cut2;
                    (void)storage_save(&k_io, &newer, &st3);
                    g_budget = -1;
                    if (storage_load(&k_io, &got, &st3, NULL) != STORAGE_OK ||
                        !(same(&got, had) || same(&got, &newer))) {
                        bad++;
                    }
                    memcpy(g_mem, snap, sizeof snap);
                }
            }
        }
    }
    printf("power cuts: %ld, old set found %ld, new set found %ld, bad %ld\n", cuts, found_old,
           found_new, bad);
    CHECK(bad == 0);
    CHECK(found_old > 0 && found_new > 0);
    /* the new set appears only once its commit word is fully written: cut ==
     * total, once per variant (a half-programmed magic byte never commits) */
    CHECK(found_new == 2);
}

/* Every slot of the HAL's storage (the stub) erased: nothing stored. */
static void erase_hal_storage(void)
{
    for (uint32_t s = 0; s < HAL_STORAGE_SLOTS; s++) {
        CHECK(hal_storage_erase(s) == HAL_OK);
    }
}

/* The app on the HAL's storage (the stub): empty -> fault flag; saved -> loaded. */
static void test_app_load(void)
{
    static app_t app;
    erase_hal_storage();
    stub_reset();
    app_init(&app, 200);
    CHECK(app_load_params(&app) == STORAGE_EEMPTY);
    CHECK(app.store.fault);
    app_step(&app, 1000);
    CHECK((app.out.flags & FLAG_PARAM_FAULT) != 0u);

    params_t p;
    params_defaults(&p);
    CHECK(params_set(&p, (uint16_t)params_find("STEER_KP", 16), 2.5f) == 0);
    storage_state_t st = {false, 0, 0, 0};
    CHECK(storage_save(&storage_hal_io, &p, &st) == STORAGE_OK);
    app_init(&app, 200);
    CHECK(app_load_params(&app) == STORAGE_OK);
    CHECK(!app.store.fault);
    CHECK_NEAR(2.5, app.params.steer_kp, 0.0);
    app_step(&app, 1000);
    CHECK((app.out.flags & FLAG_PARAM_FAULT) == 0u);
}

/* A stored set that passes storage's bounds but not the app's own check:
 * DRV_LFT 0 is within -1..1, yet neither sign. At boot that one value takes
 * its default, every other is as stored, and the fault is raised (flag and
 * the "params:" STATUSTEXT naming it), as for a value out of bounds. */
static void test_app_load_defaults_a_value_only_the_app_refuses(void)
{
    static app_t app;
    params_t p, got;
    other_set(&p); /* every value differs from its default */
    CHECK(params_set(&p, PARAM_I_lft, 0.0f) == 0);
    erase_hal_storage();
    storage_state_t st = {false, 0, 0, 0};
    CHECK(storage_save(&storage_hal_io, &p, &st) == STORAGE_OK);
    int bad = -1;
    CHECK(storage_load(&storage_hal_io, &got, &st, &bad) == STORAGE_OK); /* storage takes it */
    CHECK(same(&got, &p));

    stub_reset();
    app_init(&app, 200);
    CHECK(app_load_params(&app) == STORAGE_EVALUE);
    CHECK_NEAR(params_def(PARAM_I_lft)->def, app.params.lft, 0.0);
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        if (i != PARAM_I_lft) {
            CHECK_NEAR(params_get(&p, i), params_get(&app.params, i), 0.0);
        }
    }
    CHECK(app.store.fault);
    CHECK(app.store.fault_index == PARAM_I_lft);
    CHECK(stub_times_said("params: stored DRV_LFT out of range, default", true) == 1);
    app_step(&app, 1000);
    CHECK((app.out.flags & FLAG_PARAM_FAULT) != 0u);
}

int main(void)
{
    test_crc();
    test_empty();
    test_roundtrip_and_alternation();
    test_corruption_falls_back();
    test_seq_wraps();
    test_other_table_and_bad_values();
    test_device_errors();
    test_power_cut_everywhere();
    test_app_load();
    test_app_load_defaults_a_value_only_the_app_refuses();
    return unit_report("test_storage");
}
