/*
 * fmt.h - bounded text building for STATUSTEXT, without stdio.
 */
#ifndef PIVOT_FMT_H
#define PIVOT_FMT_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    char *buf;
    size_t cap; /* including the terminator */
    size_t len;
} fmt_t;

void fmt_init(fmt_t *f, char *buf, size_t cap);
void fmt_str(fmt_t *f, const char *s);
void fmt_strn(fmt_t *f, const char *s, size_t n);
void fmt_int(fmt_t *f, int32_t v);
/* Fixed-point with `decimals` digits (0..6); non-finite prints "nan"/"inf". */
void fmt_float(fmt_t *f, float v, int decimals);

#endif
