/* test_fmt.c - fmt: bounded text for STATUSTEXT (no stdio in the core). Every case
 * states the exact text; the buffer's capacity counts the terminator. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fmt.h"
#include "unit.h"

#define CHECK_TEXT(got, want)                                                    \
    do {                                                                         \
        g_unit_checks++;                                                         \
        if (strcmp((got), (want)) != 0) {                                        \
            g_unit_failures++;                                                   \
            fprintf(stderr, "%s:%d: expected \"%s\", got \"%s\"\n", __FILE__,    \
                    __LINE__, (want), (got));                                    \
        }                                                                        \
    } while (0)

static const char *float_text(float v, int decimals)
{
    static char buf[32];
    fmt_t f;
    fmt_init(&f, buf, sizeof buf);
    fmt_float(&f, v, decimals);
    return buf;
}

static const char *int_text(int32_t v)
{
    static char buf[32];
    fmt_t f;
    fmt_init(&f, buf, sizeof buf);
    fmt_int(&f, v);
    return buf;
}

static void test_ints(void)
{
    CHECK_TEXT(int_text(0), "0");
    CHECK_TEXT(int_text(7), "7");
    CHECK_TEXT(int_text(10), "10");
    CHECK_TEXT(int_text(-42), "-42");
    CHECK_TEXT(int_text(1019), "1019");
    CHECK_TEXT(int_text(INT32_MAX), "2147483647");
    CHECK_TEXT(int_text(INT32_MIN), "-2147483648"); /* -v overflows int32: via int64 */
}

static void test_floats(void)
{
    CHECK_TEXT(float_text(0.0f, 2), "0.00");
    CHECK_TEXT(float_text(3.14159f, 2), "3.14");
    CHECK_TEXT(float_text(2.5f, 0), "3");      /* rounds half up */
    CHECK_TEXT(float_text(0.125f, 1), "0.1");
    CHECK_TEXT(float_text(0.05f, 1), "0.1");   /* 0.05f is just above 0.05 */
    CHECK_TEXT(float_text(-12.345f, 3), "-12.345");
    CHECK_TEXT(float_text(9.9996f, 3), "10.000"); /* the carry reaches the integer part */
    CHECK_TEXT(float_text(1.05f, 2), "1.05");  /* leading zero of the fraction kept */
    CHECK_TEXT(float_text(135.0f, 3), "135.000");
    CHECK_TEXT(float_text(60.0f, 1), "60.0");
    /* decimals outside 0..6 are brought into it */
    CHECK_TEXT(float_text(1.5f, -3), "2");
    CHECK_TEXT(float_text(1.5f, 9), "1.500000");
    CHECK_TEXT(float_text(0.25f, 6), "0.250000");
    /* not finite, and too big for the fixed point (4e9 / 10^decimals) */
    CHECK_TEXT(float_text(NAN, 2), "nan");
    CHECK_TEXT(float_text(INFINITY, 2), "inf");
    CHECK_TEXT(float_text(-INFINITY, 2), "-inf");
    CHECK_TEXT(float_text(5.0e9f, 0), "big");
    CHECK_TEXT(float_text(3.0e9f, 0), "3000000000");
    CHECK_TEXT(float_text(5.0e6f, 3), "big");
    CHECK_TEXT(float_text(-5.0e9f, 0), "-big");
}

static void test_bounds(void)
{
    char buf[8];
    fmt_t f;
    fmt_init(&f, buf, sizeof buf);
    fmt_str(&f, "pot fault: wheel ");
    CHECK_TEXT(buf, "pot fau"); /* 7 characters and the terminator */
    CHECK(f.len == 7u);
    fmt_int(&f, 3);
    CHECK_TEXT(buf, "pot fau");

    fmt_init(&f, buf, sizeof buf);
    fmt_strn(&f, "wheel 1234", 6);
    CHECK_TEXT(buf, "wheel ");
    fmt_strn(&f, "ab\0cd", 5); /* stops at the terminator */
    CHECK_TEXT(buf, "wheel a");
    CHECK(f.len == 7u);

    fmt_init(&f, buf, sizeof buf);
    fmt_int(&f, -1234567);
    CHECK_TEXT(buf, "-123456");

    char one[1] = {'x'};
    fmt_init(&f, one, sizeof one);
    CHECK(one[0] == '\0');
    fmt_str(&f, "abc");
    CHECK(one[0] == '\0' && f.len == 0u);

    char none[2] = {'x', 'y'};
    fmt_init(&f, none, 0u); /* no room at all: nothing written */
    fmt_str(&f, "abc");
    CHECK(none[0] == 'x' && none[1] == 'y' && f.len == 0u);
}

int main(void)
{
    test_ints();
    test_floats();
    test_bounds();
    return unit_report("test_fmt");
}
