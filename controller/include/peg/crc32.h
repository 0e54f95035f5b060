/* CRC-32/ISO-HDLC, the packets' checksum (docs/protocol.md, "Conventions"). */
#ifndef PEG_CRC32_H
#define PEG_CRC32_H

#include <stddef.h>
#include <stdint.h>

/* CRC32 of data[0..len): polynomial 0x04C11DB7 reflected, initial value and final XOR
 * 0xFFFFFFFF; the same value as Python's zlib.crc32. */
uint32_t peg_crc32(const uint8_t *data, size_t len);

#endif
