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

static const double PEG_PI = 3.14159265358979323846;

void peg_rpy_to_matrix(const double rpy_deg[3], double m[9])
{
    const double k = PEG_PI / 180.0;
    double cx = cos(rpy_deg[0] * k), sx = sin(rpy_deg[0] * k);
    double cy = cos(rpy_deg[1] * k), sy = sin(rpy_deg[1] * k);
    double cz = cos(rpy_deg[2] * k), sz = sin(rpy_deg[2] * k);
    m[0] = cz * cy;
    m[1] = cz * sy * sx - sz * cx;
    m[2] = cz * sy * cx + sz * sx;
    m[3] = sz * cy;
    m[4] = sz * sy * sx + cz * cx;
    m[5] = sz * sy * cx - cz * sx;
    m[6] = -sy;
    m[7] = cy * sx;
    m[8] = cy * cx;
}

void peg_matrix_to_rpy(const double m[9], double rpy_deg[3])
{
    const double k = 180.0 / PEG_PI;
    double s = -m[6];
    s = s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s);
    rpy_deg[1] = asin(s) * k;
    if (fabs(s) > 1.0 - 1e-12) { /* gimbal lock: the roll folded into the yaw */
        rpy_deg[0] = 0.0;
        rpy_deg[2] = atan2(-m[1], m[4]) * k;
    } else {
        rpy_deg[0] = atan2(m[7], m[8]) * k;
        rpy_deg[2] = atan2(m[3], m[0]) * k;
    }
    if (rpy_deg[0] <= -180.0) rpy_deg[0] += 360.0;
    if (rpy_deg[2] <= -180.0) rpy_deg[2] += 360.0;
}

void peg_matrix_mul(const double a[9], const double b[9], double out[9])
{
    double r[9];
    int i, j;
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) {
            r[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
        }
    }
    for (i = 0; i < 9; i++) out[i] = r[i];
}

void peg_tool_from_relative(const double rel_deg[3], const double nominal_deg[3], double tool_deg[3])
{
    double r[9], n[9], t[9];
    peg_rpy_to_matrix(rel_deg, r);
    peg_rpy_to_matrix(nominal_deg, n);
    peg_matrix_mul(r, n, t);
    peg_matrix_to_rpy(t, tool_deg);
}

void peg_relative_from_tool(const double tool_deg[3], const double nominal_deg[3], double rel_deg[3])
{
    double t[9], n[9], nt[9], r[9];
    int i, j;
    peg_rpy_to_matrix(tool_deg, t);
    peg_rpy_to_matrix(nominal_deg, n);
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) nt[3 * i + j] = n[3 * j + i];
    }
    peg_matrix_mul(t, nt, r);
    peg_matrix_to_rpy(r, rel_deg);
}
