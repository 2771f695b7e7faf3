/* A minimal test harness for the host-built C tests: CHECK counts and reports failures, RUN runs one test. */
#ifndef IOB_CHECK_H
#define IOB_CHECK_H

#include <stdio.h>

static unsigned long check_count, check_failures;

#define CHECK(cond)                                                                      \
    do {                                                                                 \
        check_count++;                                                                   \
        if (!(cond)) {                                                                   \
            check_failures++;                                                            \
            fprintf(stderr, "%s:%d: %s: CHECK(%s) failed\n", __FILE__, __LINE__, __func__, #cond); \
        }                                                                                \
    } while (0)

#define CHECK_EQ(a, b)                                                                   \
    do {                                                                                 \
        long long check_a = (long long)(a), check_b = (long long)(b);                    \
        check_count++;                                                                   \
        if (check_a != check_b) {                                                        \
            check_failures++;                                                            \
            fprintf(stderr, "%s:%d: %s: %s == %lld, expected %s == %lld\n", __FILE__, __LINE__, __func__, #a, check_a, #b, \
                    check_b);                                                            \
        }                                                                                \
    } while (0)

#define RUN(test) (test(), tests_run++)

#endif
