#include "params.h"

#include <math.h>
#include <stddef.h>

static const param_def_t k_defs[] = {
#define PARAM_DEF(field, name, kind, min, max, def) \
    {name, kind, min, max, def, (uint16_t)offsetof(params_t, field)},
    PARAM_LIST(PARAM_DEF)
#undef PARAM_DEF
};

_Static_assert(sizeof(params_t) / sizeof(float) <= 64u, "too many params for a storage slot");
_Static_assert(sizeof(params_t) / sizeof(float) == (size_t)PARAM_I_COUNT, "one index per param");

static float *field_ptr(params_t *p, uint16_t i)
{
    return (float *)(void *)((uint8_t *)p + k_defs[i].offset);
}

static const float *field_cptr(const params_t *p, uint16_t i)
{
    return (const float *)(const void *)((const uint8_t *)p + k_defs[i].offset);
}

void params_defaults(params_t *p)
{
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        *field_ptr(p, i) = k_defs[i].def;
    }
}

const param_def_t *params_def(uint16_t i)
{
    return (i < PARAM_COUNT) ? &k_defs[i] : NULL;
}

int params_find(const char *id, uint16_t id_len)
{
    if (id_len > 16u) {
        id_len = 16u;
    }
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        const char *n = k_defs[i].name;
        uint16_t j = 0;
        while (j < id_len && id[j] != '\0' && n[j] != '\0' && id[j] == n[j]) {
            j++;
        }
        const bool id_end = (j == id_len) || (id[j] == '\0');
        if (id_end && n[j] == '\0') {
            return (int)i;
        }
    }
    return -1;
}

float params_get(const params_t *p, uint16_t i)
{
    return (i < PARAM_COUNT) ? *field_cptr(p, i) : 0.0f;
}

static int check(uint16_t i, float v)
{
    if (!isfinite(v)) {
        return PARAMS_ENAN;
    }
    if (v < k_defs[i].min || v > k_defs[i].max) {
        return PARAMS_ERANGE;
    }
    const float whole = (float)(int32_t)v;
    if (k_defs[i].kind == PARAM_INT && (v > whole || v < whole)) {
        return PARAMS_EINT;
    }
    return 0;
}

int params_set(params_t *p, uint16_t i, float v)
{
    if (i >= PARAM_COUNT) {
        return PARAMS_EUNKNOWN;
    }
    const int rc = check(i, v);
    if (rc == 0) {
        *field_ptr(p, i) = v;
    }
    return rc;
}

int params_validate(const params_t *p)
{
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        if (check(i, *field_cptr(p, i)) != 0) {
            return (int)i;
        }
    }
    return -1;
}
