/* SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104) for the link's optional pre-shared key
 * (docs/protocol.md, "Authentication"). No allocation; every buffer is the caller's. */
#ifndef PEG_SHA256_H
#define PEG_SHA256_H

#include <stddef.h>
#include <stdint.h>

#define PEG_SHA256_SIZE 32u
#define PEG_SHA256_BLOCK 64u

typedef struct {
    uint32_t h[8];
    uint64_t length;             /* bytes hashed so far */
    uint8_t block[PEG_SHA256_BLOCK];
    size_t used;                 /* bytes in block */
} peg_sha256;

void peg_sha256_init(peg_sha256 *s);
void peg_sha256_update(peg_sha256 *s, const uint8_t *data, size_t len);
void peg_sha256_final(peg_sha256 *s, uint8_t out[PEG_SHA256_SIZE]);

/* HMAC-SHA256 of the concatenation part1 || part2 (either may be empty) under key. */
void peg_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *part1, size_t len1,
                     const uint8_t *part2, size_t len2, uint8_t out[PEG_SHA256_SIZE]);

#endif
