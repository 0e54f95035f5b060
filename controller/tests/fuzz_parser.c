/* Fuzz target of the packet parser and the core's receive path.
 *
 * With libFuzzer (clang -fsanitize=fuzzer -DPEG_LIBFUZZER): LLVMFuzzerTestOneInput.
 * Without it (gcc): a seeded random harness, `build/fuzz N [SEED]`, that feeds N inputs:
 * random bytes, and valid packets mutated (bit flips, truncation, extension, a rewritten
 * length or mode or flags, a NaN) with the CRC made right again half of the time so the
 * deeper checks are reached. Invariants, checked on every input:
 *   - decoding never reads outside the input (AddressSanitizer) nor invokes undefined
 *     behaviour (UBSan);
 *   - an input that does not decode as a command changes nothing in a running core: state,
 *     reference wrench, sequence tracking and reply count stay as they were;
 *   - a reference wrench is always finite and within the limits. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "peg/core.h"
#include "peg/crc32.h"

static uint64_t rng = 0x9E3779B97F4A7C15ull;

static uint32_t next32(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (uint32_t)(rng >> 16);
}

static uint32_t session_rng(void *ctx)
{
    (void)ctx;
    return next32() | 1u;
}

static const peg_addr PC = {0x7F000001u, 40000u};

static peg_core running_core(void)
{
    peg_core c;
    peg_config cfg;
    peg_command cmd;
    uint8_t p[PEG_COMMAND_AUTH_SIZE];
    uint8_t reply[PEG_STATE_SIZE];
    peg_sensors s;
    size_t n;
    static const double start[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0};
    memset(&s, 0, sizeof s);
    s.pose[2] = 1.0;
    peg_config_defaults(&cfg);
    cfg.counts_per_n = 100.0; /* a scale set: force control starts */
    cfg.counts_per_nm = 1000.0;
    peg_core_init(&c, &cfg, session_rng, NULL);
    memset(&cmd, 0, sizeof cmd);
    cmd.seq = 1;
    cmd.mode = PEG_MODE_START_LINK;
    n = peg_encode_command(&cmd, NULL, 0, 0, p, sizeof p);
    peg_core_receive(&c, p, n, PC, 1000);
    peg_core_reply(&c, &s, 1000, reply, sizeof reply);
    cmd.seq = 2;
    cmd.mode = PEG_MODE_RESET;
    memcpy(cmd.start_pose, start, sizeof start);
    n = peg_encode_command(&cmd, NULL, 0, 0, p, sizeof p);
    if (peg_core_receive(&c, p, n, PC, 2000) == PEG_DO_MOVE) {
        peg_core_move_done(&c, c.start_pose);
    }
    cmd.seq = 3;
    cmd.mode = PEG_MODE_RUN;
    cmd.wrench[2] = -5.0;
    n = peg_encode_command(&cmd, NULL, 0, 0, p, sizeof p);
    peg_core_receive(&c, p, n, PC, 3000);
    return c;
}

static int check_one(const uint8_t *data, size_t len)
{
    static int ready = 0;
    static peg_core base;
    peg_core c;
    peg_command cmd;
    peg_state st;
    peg_decode_result r;
    unsigned i;
    if (!ready) {
        base = running_core();
        ready = 1;
    }
    (void)peg_decode_state(data, len, &st);
    r = peg_decode_command(data, len, &cmd);
    c = base;
    (void)peg_core_receive(&c, data, len, PC, 4000);
    if (r != PEG_DECODE_OK) {
        if (c.state != base.state || c.last_cmd_seq != base.last_cmd_seq || c.counts.replies != base.counts.replies ||
            memcmp(c.reference, base.reference, sizeof c.reference) != 0) {
            fprintf(stderr, "an invalid packet (%s, %zu bytes) changed the core\n", peg_decode_reason(r), len);
            return 1;
        }
    }
    for (i = 0; i < 6; i++) {
        if (!isfinite(c.reference[i])) {
            fprintf(stderr, "reference wrench %g not finite\n", c.reference[i]);
            return 1;
        }
    }
    for (i = 0; i < 2; i++) { /* the force and torque norms */
        const double *v = c.reference + 3 * i;
        double lim = i == 0 ? c.cfg.max_force_n : c.cfg.max_torque_nm;
        double norm = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        if (norm > lim * (1.0 + 1e-12)) {
            fprintf(stderr, "reference %s norm %g beyond %g\n", i == 0 ? "force" : "torque", norm, lim);
            return 1;
        }
    }
    return 0;
}

#ifdef PEG_LIBFUZZER
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (check_one(data, size) != 0) {
        abort();
    }
    return 0;
}
#else
static void reseal(uint8_t *p, size_t n)
{
    uint32_t crc;
    if (n < PEG_MIN_PACKET) {
        return;
    }
    crc = peg_crc32(p, n - 4);
    p[n - 4] = (uint8_t)crc;
    p[n - 3] = (uint8_t)(crc >> 8);
    p[n - 2] = (uint8_t)(crc >> 16);
    p[n - 1] = (uint8_t)(crc >> 24);
}

static size_t make_input(uint8_t *buf, size_t cap)
{
    uint32_t kind = next32() % 4u;
    size_t n, i;
    if (kind == 0) { /* random bytes of a random length */
        n = next32() % cap;
        for (i = 0; i < n; i++) {
            buf[i] = (uint8_t)next32();
        }
        return n;
    } else {
        peg_command cmd;
        uint8_t key[32];
        memset(&cmd, 0, sizeof cmd);
        cmd.seq = next32();
        cmd.mode = (uint8_t)(1u + next32() % 7u);
        for (i = 0; i < 6; i++) {
            cmd.wrench[i] = ((double)(int32_t)next32()) / 1e6;
            cmd.start_pose[i] = ((double)(int32_t)next32()) / 1e7;
        }
        for (i = 0; i < sizeof key; i++) {
            key[i] = (uint8_t)i;
        }
        n = peg_encode_command(&cmd, (next32() & 1u) ? key : NULL, sizeof key, 0, buf, cap);
        switch (next32() % 6u) {
        case 0: /* flip bits */
            for (i = 0; i < 1u + next32() % 4u; i++) {
                buf[next32() % n] ^= (uint8_t)(1u << (next32() % 8u));
            }
            break;
        case 1: /* truncate */
            n = next32() % n;
            break;
        case 2: /* extend */
            while (n < cap && (next32() % 8u) != 0u) {
                buf[n++] = (uint8_t)next32();
            }
            break;
        case 3: /* the length field */
            buf[6] = (uint8_t)next32();
            buf[7] = (uint8_t)(next32() % 2u);
            break;
        case 4: /* mode, flags, version or type */
            buf[4u + next32() % 22u] = (uint8_t)next32();
            break;
        default: { /* a NaN or an infinity in a value */
            uint64_t bits = (next32() & 1u) ? 0x7FF8000000000001ull : 0x7FF0000000000000ull;
            size_t at = 32u + 8u * (next32() % 12u);
            for (i = 0; i < 8; i++) {
                buf[at + i] = (uint8_t)(bits >> (8u * i));
            }
            break;
        }
        }
        if (next32() & 1u) {
            reseal(buf, n);
        }
        return n;
    }
}

int main(int argc, char **argv)
{
    unsigned long long n = argc > 1 ? strtoull(argv[1], NULL, 10) : 100000ull, i;
    uint8_t buf[512];
    if (argc > 2) {
        rng = strtoull(argv[2], NULL, 10) | 1u;
    }
    for (i = 0; i < n; i++) {
        size_t len = make_input(buf, sizeof buf);
        if (check_one(buf, len) != 0) {
            fprintf(stderr, "input %llu failed\n", i);
            return 1;
        }
    }
    printf("%llu inputs, no failure\n", n);
    return 0;
}
#endif
