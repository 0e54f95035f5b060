/* Conversions between the protocol's units (mm, deg, N, N m as doubles) and the YRC1000's
 * integers: MP_COORD positions in µm and angles in 0.0001 deg, force-control data in counts
 * of a unit set at build time. Every conversion rounds to nearest and saturates instead of
 * overflowing; a non-finite input gives 0 and a flag. */
#ifndef PEG_UNITS_H
#define PEG_UNITS_H

#include <stdint.h>

#define PEG_UM_PER_MM 1000.0
#define PEG_TENTH_MDEG_PER_DEG 10000.0 /* MP_COORD rx, ry, rz: 0.0001 deg */

/* The force-control API's units (mpFcsGetForceData, mpFcsSetReferenceForce): counts per
 * N and per N m. Not verified against a controller here: set them to your sensor's
 * (docs/controller.md, "Units"). */
#ifndef PEG_FCS_COUNTS_PER_N
#define PEG_FCS_COUNTS_PER_N 100.0
#endif
#ifndef PEG_FCS_COUNTS_PER_NM
#define PEG_FCS_COUNTS_PER_NM 1000.0
#endif

/* round(value * scale) as int32, saturated to [-2^31 + 1, 2^31 - 1]; *bad set to 1 when
 * value is not finite (then 0) or saturated (when bad is not NULL). */
int32_t peg_to_counts(double value, double scale, int *bad);
double peg_from_counts(int32_t counts, double scale);

#endif
