/* Conversions between the protocol's units (mm, deg, N, N m as doubles) and the YRC1000's
 * integers: MP_COORD positions in µm and angles in 0.0001 deg, force-control data in counts
 * of a unit set at build time. Every conversion rounds to nearest and saturates instead of
 * overflowing; a non-finite input gives 0 and a flag. */
#ifndef PEG_UNITS_H
#define PEG_UNITS_H

#include <stdint.h>

#define PEG_UM_PER_MM 1000.0
#define PEG_TENTH_MDEG_PER_DEG 10000.0 /* MP_COORD rx, ry, rz: 0.0001 deg */

/* The force-control API's scale (counts per N and per N m) has no default here: it is the
 * robot's, measured (peg_config counts_per_n / counts_per_nm; docs/controller.md, "Force
 * units"). */

/* round(value * scale) as int32, saturated to [-2^31 + 1, 2^31 - 1]; *bad set to 1 when
 * value is not finite (then 0) or saturated (when bad is not NULL). */
int32_t peg_to_counts(double value, double scale, int *bad);
double peg_from_counts(int32_t counts, double scale);

/* Orientations as the YRC1000 gives them (MP_COORD rx, ry, rz, deg): R = Rz(rz) Ry(ry) Rx(rx),
 * rotations about the fixed x, then y, then z axes (the quaternion MotoROS2 builds from
 * MP_COORD angles). Matrices are row-major 3x3. */
void peg_rpy_to_matrix(const double rpy_deg[3], double m[9]);
/* The angles of a rotation matrix: rx, rz in (-180, 180], ry in [-90, 90]. */
void peg_matrix_to_rpy(const double m[9], double rpy_deg[3]);
/* out = a b (3x3). */
void peg_matrix_mul(const double a[9], const double b[9], double out[9]);
/* The tool orientation of a rotation rel (the protocol's roll, pitch, yaw, about the hole
 * frame's axes, parallel to the base frame's) from the taught nominal tool orientation:
 * R_tool = R(rel) R(nominal). */
void peg_tool_from_relative(const double rel_deg[3], const double nominal_deg[3], double tool_deg[3]);
/* Its inverse: R(rel) = R_tool R(nominal)^T. */
void peg_relative_from_tool(const double tool_deg[3], const double nominal_deg[3], double rel_deg[3]);

#endif
