/* A minimal test harness: CHECK counts failures and says where; no allocation. */
#ifndef PEG_CHECK_H
#define PEG_CHECK_H

#include <stdio.h>

extern int peg_failures;
extern int peg_checks;

#define CHECK(cond)                                                                  \
    do {                                                                             \
        peg_checks++;                                                                \
        if (!(cond)) {                                                               \
            peg_failures++;                                                          \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
        }                                                                            \
    } while (0)

#endif
