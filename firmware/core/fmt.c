#include "fmt.h"

#include <math.h>

void fmt_init(fmt_t *f, char *buf, size_t cap)
{
    f->buf = buf;
    f->cap = cap;
    f->len = 0;
    if (cap > 0u) {
        buf[0] = '\0';
    }
}

static void put(fmt_t *f, char c)
{
    if (f->len + 1u < f->cap) {
        f->buf[f->len++] = c;
        f->buf[f->len] = '\0';
    }
}

void fmt_strn(fmt_t *f, const char *s, size_t n)
{
    for (size_t i = 0; i < n && s[i] != '\0'; i++) {
        put(f, s[i]);
    }
}

void fmt_str(fmt_t *f, const char *s)
{
    fmt_strn(f, s, f->cap);
}

static void put_u32(fmt_t *f, uint32_t u)
{
    char tmp[10];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + (char)(u % 10u));
        u /= 10u;
    } while (u != 0u && n < 10);
    while (n > 0) {
        put(f, tmp[--n]);
    }
}

void fmt_int(fmt_t *f, int32_t v)
{
    if (v < 0) {
        put(f, '-');
        put_u32(f, (uint32_t)(-(int64_t)v));
    } else {
        put_u32(f, (uint32_t)v);
    }
}

void fmt_float(fmt_t *f, float v, int decimals)
{
    if (isnan(v)) {
        fmt_str(f, "nan");
        return;
    }
    if (isinf(v)) {
        fmt_str(f, v > 0.0f ? "inf" : "-inf");
        return;
    }
    if (decimals < 0) {
        decimals = 0;
    } else if (decimals > 6) {
        decimals = 6;
    }
    if (v < 0.0f) {
        put(f, '-');
        v = -v;
    }
    uint32_t scale = 1;
    for (int i = 0; i < decimals; i++) {
        scale *= 10u;
    }
    if (v > 4.0e9f / (float)scale) {
        fmt_str(f, "big");
        return;
    }
    const uint32_t fixed = (uint32_t)(v * (float)scale + 0.5f);
    put_u32(f, fixed / scale);
    if (decimals > 0) {
        put(f, '.');
        uint32_t frac = fixed % scale;
        for (uint32_t div = scale / 10u; div > 0u; div /= 10u) {
            put(f, (char)('0' + (char)(frac / div)));
            frac %= div;
        }
    }
}
