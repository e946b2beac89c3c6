/* unit.h - a minimal test harness: CHECK records failures, the process exit
 * code tells CTest. Messages state the expected and the measured value. */
#ifndef PIVOT_UNIT_H
#define PIVOT_UNIT_H

#include <math.h>
#include <stdio.h>

static int g_unit_failures = 0;
static int g_unit_checks = 0;

#define CHECK(cond)                                                              \
    do {                                                                         \
        g_unit_checks++;                                                         \
        if (!(cond)) {                                                           \
            g_unit_failures++;                                                   \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
        }                                                                        \
    } while (0)

#define CHECK_NEAR(expected, measured, eps)                                      \
    do {                                                                         \
        const double e_ = (double)(expected), m_ = (double)(measured);           \
        g_unit_checks++;                                                         \
        if (!(fabs(e_ - m_) <= (double)(eps))) {                                 \
            g_unit_failures++;                                                   \
            fprintf(stderr, "%s:%d: %s: expected %.6f, measured %.6f (eps %.2g)\n", \
                    __FILE__, __LINE__, #measured, e_, m_, (double)(eps));       \
        }                                                                        \
    } while (0)

static inline int unit_report(const char *name)
{
    printf("%s: %d checks, %d failed\n", name, g_unit_checks, g_unit_failures);
    return g_unit_failures == 0 ? 0 : 1;
}

#endif
