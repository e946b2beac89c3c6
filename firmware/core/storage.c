#include "storage.h"

#include <string.h>

const storage_io_t storage_hal_io = {hal_storage_read, hal_storage_erase, hal_storage_write};

#define BODY_MAX_BYTES (4u * 64u)

uint32_t storage_crc32(uint32_t crc, const void *data, size_t n)
{
    const uint8_t *b = (const uint8_t *)data;
    crc = ~crc;
    for (size_t i = 0; i < n; i++) {
        crc ^= b[i];
        for (int k = 0; k < 8; k++) {
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
        }
    }
    return ~crc;
}

uint32_t storage_table_id(void)
{
    uint32_t crc = 0;
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        const char *n = params_def(i)->name;
        crc = storage_crc32(crc, n, strlen(n) + 1u); /* with the terminator */
    }
    return crc;
}

static void put_u16(uint8_t *b, uint16_t v)
{
    b[0] = (uint8_t)(v & 0xFFu);
    b[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *b, uint32_t v)
{
    for (int i = 0; i < 4; i++) {
        b[i] = (uint8_t)((v >> (8 * i)) & 0xFFu);
    }
}

static uint16_t get_u16(const uint8_t *b)
{
    return (uint16_t)(b[0] | (uint16_t)(b[1] << 8));
}

static uint32_t get_u32(const uint8_t *b)
{
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}

/* float <-> little-endian bytes without assuming the host's byte order */
static void put_f32(uint8_t *b, float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    put_u32(b, u);
}

static float get_f32(const uint8_t *b)
{
    const uint32_t u = get_u32(b);
    float v;
    memcpy(&v, &u, sizeof v);
    return v;
}

typedef struct {
    uint8_t header[STORAGE_HEADER_SIZE];
    uint8_t body[BODY_MAX_BYTES];
    uint16_t count;
    uint32_t seq;
    bool valid;
    bool same_table;
} slot_image_t;

/* Read slot s and check it. Returns 0 or STORAGE_EIO. */
static int read_slot(const storage_io_t *io, uint32_t s, slot_image_t *img)
{
    img->valid = false;
    img->same_table = false;
    if (io->read(s, 0, img->header, sizeof img->header) != HAL_OK) {
        return STORAGE_EIO;
    }
    const uint32_t magic = get_u32(&img->header[0]);
    const uint16_t version = get_u16(&img->header[4]);
    img->count = get_u16(&img->header[6]);
    img->seq = get_u32(&img->header[8]);
    if (magic != STORAGE_MAGIC || version != STORAGE_VERSION || img->count == 0u ||
        img->count > BODY_MAX_BYTES / 4u) {
        return 0;
    }
    const size_t body_len = 4u * (size_t)img->count;
    if (io->read(s, STORAGE_HEADER_SIZE, img->body, body_len) != HAL_OK) {
        return STORAGE_EIO;
    }
    uint32_t crc = storage_crc32(0, &img->header[4], 12u);
    crc = storage_crc32(crc, img->body, body_len);
    if (crc != get_u32(&img->header[16])) {
        return 0;
    }
    img->valid = true;
    img->same_table = img->count == PARAM_COUNT && get_u32(&img->header[12]) == storage_table_id();
    return 0;
}

/* a is newer than b in serial-number arithmetic */
static bool seq_newer(uint32_t a, uint32_t b)
{
    return (int32_t)(a - b) > 0;
}

int storage_load(const storage_io_t *io, params_t *p, storage_state_t *st, int *bad_index)
{
    static slot_image_t img[HAL_STORAGE_SLOTS]; /* not on the stack: ~550 bytes */
    params_defaults(p);
    memset(st, 0, sizeof *st);
    if (bad_index != NULL) {
        *bad_index = -1;
    }
    int io_rc = 0;
    for (uint32_t s = 0; s < HAL_STORAGE_SLOTS; s++) {
        if (read_slot(io, s, &img[s]) != 0) {
            io_rc = STORAGE_EIO;
        }
        if (img[s].valid) {
            st->slots_valid = (uint8_t)(st->slots_valid | (1u << s));
        }
    }
    int best = -1;
    for (uint32_t s = 0; s < HAL_STORAGE_SLOTS; s++) {
        if (img[s].valid && (best < 0 || seq_newer(img[s].seq, img[best].seq))) {
            best = (int)s;
        }
    }
    if (best < 0) {
        return io_rc != 0 ? io_rc : STORAGE_EEMPTY;
    }
    /* The newest valid set decides where the next save goes, even when it is
     * of another table: it is never the slot overwritten next. */
    st->valid = true;
    st->slot = (uint8_t)best;
    st->seq = img[best].seq;
    if (!img[best].same_table) {
        return STORAGE_ETABLE;
    }
    int rc = STORAGE_OK;
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        const float v = get_f32(&img[best].body[4u * i]);
        if (params_set(p, i, v) != 0) {
            if (rc == STORAGE_OK && bad_index != NULL) {
                *bad_index = (int)i;
            }
            rc = STORAGE_EVALUE; /* keeps the default already in *p */
        }
    }
    return rc;
}

int storage_save(const storage_io_t *io, const params_t *p, storage_state_t *st)
{
    static uint8_t body[BODY_MAX_BYTES];
    static uint8_t check[BODY_MAX_BYTES];
    uint8_t header[STORAGE_HEADER_SIZE];
    const uint32_t slot = st->valid ? (st->slot ^ 1u) : 0u;
    const uint32_t seq = st->valid ? st->seq + 1u : 1u;
    const size_t body_len = 4u * (size_t)PARAM_COUNT;

    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        put_f32(&body[4u * i], params_get(p, i));
    }
    put_u32(&header[0], STORAGE_MAGIC);
    put_u16(&header[4], (uint16_t)STORAGE_VERSION);
    put_u16(&header[6], PARAM_COUNT);
    put_u32(&header[8], seq);
    put_u32(&header[12], storage_table_id());
    uint32_t crc = storage_crc32(0, &header[4], 12u);
    crc = storage_crc32(crc, body, body_len);
    put_u32(&header[16], crc);

    /* erase, body, header without the magic, then the magic (commit) */
    if (io->erase(slot) != HAL_OK ||
        io->write(slot, STORAGE_HEADER_SIZE, body, body_len) != HAL_OK ||
        io->write(slot, 4u, &header[4], STORAGE_HEADER_SIZE - 4u) != HAL_OK ||
        io->write(slot, 0u, &header[0], 4u) != HAL_OK) {
        return STORAGE_EIO;
    }
    uint8_t hcheck[STORAGE_HEADER_SIZE];
    if (io->read(slot, 0u, hcheck, sizeof hcheck) != HAL_OK ||
        io->read(slot, STORAGE_HEADER_SIZE, check, body_len) != HAL_OK) {
        return STORAGE_EIO;
    }
    if (memcmp(hcheck, header, sizeof header) != 0 || memcmp(check, body, body_len) != 0) {
        return STORAGE_EVERIFY;
    }
    st->valid = true;
    st->slot = (uint8_t)slot;
    st->seq = seq;
    st->slots_valid = (uint8_t)(st->slots_valid | (1u << slot));
    return STORAGE_OK;
}

const char *storage_error_text(int rc)
{
    switch (rc) {
    case STORAGE_OK:
        return "ok";
    case STORAGE_EEMPTY:
        return "no valid set (empty or corrupt)";
    case STORAGE_ETABLE:
        return "stored set is of another param table";
    case STORAGE_EIO:
        return "storage device error";
    case STORAGE_EVERIFY:
        return "read-back mismatch";
    case STORAGE_EVALUE:
        return "stored value out of bounds";
    default:
        return "unknown error";
    }
}
