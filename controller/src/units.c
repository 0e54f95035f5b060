#include "peg/units.h"

#include <math.h>
#include <stddef.h>

int32_t peg_to_counts(double value, double scale, int *bad)
{
    double v = value * scale;
    const double hi = 2147483647.0, lo = -2147483647.0;
    if (!isfinite(v)) {
        if (bad != NULL) *bad = 1;
        return 0;
    }
    v = (v >= 0.0) ? floor(v + 0.5) : -floor(-v + 0.5);
    if (v > hi) {
        if (bad != NULL) *bad = 1;
        return (int32_t)hi;
    }
    if (v < lo) {
        if (bad != NULL) *bad = 1;
        return (int32_t)lo;
    }
    return (int32_t)v;
}

double peg_from_counts(int32_t counts, double scale)
{
    return (double)counts / scale;
}
