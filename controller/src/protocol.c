#include "peg/protocol.h"

#include <math.h>
#include <string.h>

#include "peg/crc32.h"
#include "peg/sha256.h"

/* This file stores doubles as their IEEE 754 bit patterns. */
typedef char peg_double_is_64_bits[(sizeof(double) == 8 && sizeof(uint64_t) == 8) ? 1 : -1];

static const char *const REASONS[PEG_DECODE_REASONS] = {"ok",     "short", "magic", "version",
                                                        "type",   "length", "crc",   "value"};

const char *peg_decode_reason(peg_decode_result r)
{
    return ((unsigned)r < PEG_DECODE_REASONS) ? REASONS[r] : "unknown";
}

/* --- little-endian fields ------------------------------------------------------------- */
static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put32(uint8_t *p, uint32_t v)
{
    unsigned i;
    for (i = 0; i < 4; i++) {
        p[i] = (uint8_t)(v >> (8u * i));
    }
}

static void put64(uint8_t *p, uint64_t v)
{
    unsigned i;
    for (i = 0; i < 8; i++) {
        p[i] = (uint8_t)(v >> (8u * i));
    }
}

static void put_f64(uint8_t *p, double v)
{
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    put64(p, bits);
}

static uint16_t get16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static uint64_t get64(const uint8_t *p)
{
    return (uint64_t)get32(p) | ((uint64_t)get32(p + 4) << 32);
}

static double get_f64(const uint8_t *p)
{
    uint64_t bits = get64(p);
    double v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

static void put_header(uint8_t *p, uint8_t type, uint16_t size, uint32_t seq, uint32_t echo, uint64_t t)
{
    p[0] = 'P';
    p[1] = 'E';
    p[2] = 'G';
    p[3] = 'H';
    p[4] = (uint8_t)PEG_VERSION;
    p[5] = type;
    put16(p + 6, size);
    put32(p + 8, seq);
    put32(p + 12, echo);
    put64(p + 16, t);
}

static void seal(uint8_t *p, size_t size)
{
    put32(p + size - 4u, peg_crc32(p, size - 4u));
}

/* --- header checks, in the order of docs/protocol.md ("Validation") -------------------- */
static peg_decode_result check_header(const uint8_t *data, size_t len, uint8_t want_type, size_t size_a,
                                      size_t size_b)
{
    uint16_t length;
    if (data == NULL || len < PEG_MIN_PACKET) {
        return PEG_ERR_SHORT;
    }
    if (data[0] != 'P' || data[1] != 'E' || data[2] != 'G' || data[3] != 'H') {
        return PEG_ERR_MAGIC;
    }
    if (data[4] != PEG_VERSION) {
        return PEG_ERR_VERSION;
    }
    if (data[5] != want_type) {
        return PEG_ERR_TYPE;
    }
    length = get16(data + 6);
    if ((len != size_a && len != size_b) || (size_t)length != len) {
        return PEG_ERR_LENGTH;
    }
    if (get32(data + len - 4u) != peg_crc32(data, len - 4u)) {
        return PEG_ERR_CRC;
    }
    return PEG_DECODE_OK;
}

static int all_finite(const double *v, unsigned n)
{
    unsigned i;
    for (i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

peg_decode_result peg_decode_command(const uint8_t *data, size_t len, peg_command *out)
{
    peg_command c;
    unsigned i;
    uint8_t flags;
    peg_decode_result r = check_header(data, len, PEG_TYPE_COMMAND, PEG_COMMAND_SIZE, PEG_COMMAND_AUTH_SIZE);
    if (r != PEG_DECODE_OK) {
        return r;
    }
    memset(&c, 0, sizeof c);
    c.seq = get32(data + 8);
    c.t_send_ns = get64(data + 16);
    c.mode = data[24];
    flags = data[25];
    c.tagged = (uint8_t)(len == PEG_COMMAND_AUTH_SIZE);
    if (c.mode < PEG_MODE_START_LINK || c.mode > PEG_MODE_CONFIGURE) {
        return PEG_ERR_VALUE;
    }
    if (flags != (c.tagged ? PEG_FLAG_AUTH : 0u)) {
        return PEG_ERR_VALUE;
    }
    for (i = 0; i < 6; i++) {
        c.wrench[i] = get_f64(data + 32 + 8 * i);
        c.start_pose[i] = get_f64(data + 80 + 8 * i);
    }
    if (!all_finite(c.wrench, 6) || !all_finite(c.start_pose, 6)) {
        return PEG_ERR_VALUE;
    }
    if (out != NULL) {
        *out = c;
    }
    return PEG_DECODE_OK;
}

peg_decode_result peg_decode_state(const uint8_t *data, size_t len, peg_state *out)
{
    peg_state s;
    unsigned i;
    peg_decode_result r = check_header(data, len, PEG_TYPE_STATE, PEG_STATE_SIZE, PEG_STATE_SIZE);
    if (r != PEG_DECODE_OK) {
        return r;
    }
    memset(&s, 0, sizeof s);
    s.seq = get32(data + 8);
    s.echo_seq = get32(data + 12);
    s.t_send_ns = get64(data + 16);
    s.t_echo_ns = get64(data + 24);
    s.state = data[32];
    s.detail = data[33];
    s.status = get32(data + 36);
    s.period_us = get32(data + 40);
    s.session = get32(data + 44);
    s.time_ns = get64(data + 48);
    for (i = 0; i < 6; i++) {
        s.pose[i] = get_f64(data + 56 + 8 * i);
        s.wrench[i] = get_f64(data + 104 + 8 * i);
        s.applied_wrench[i] = get_f64(data + 152 + 8 * i);
    }
    s.penetration_um = get_f64(data + 200);
    if (s.state > PEG_FAULT || (s.status & ~PEG_STATUS_ALL) != 0u) {
        return PEG_ERR_VALUE;
    }
    if (!all_finite(s.pose, 6) || !all_finite(s.wrench, 6) || !all_finite(s.applied_wrench, 6) ||
        !isfinite(s.penetration_um)) {
        return PEG_ERR_VALUE;
    }
    if (out != NULL) {
        *out = s;
    }
    return PEG_DECODE_OK;
}

static void command_tag(const uint8_t *key, size_t key_len, uint32_t session, const uint8_t *signed_bytes,
                        uint8_t tag[PEG_SHA256_SIZE])
{
    uint8_t prefix[4];
    put32(prefix, session);
    peg_hmac_sha256(key, key_len, prefix, sizeof prefix, signed_bytes, PEG_SIGNED_SIZE, tag);
}

size_t peg_encode_command(const peg_command *cmd, const uint8_t *key, size_t key_len, uint32_t session,
                          uint8_t *out, size_t cap)
{
    size_t size = (key != NULL) ? PEG_COMMAND_AUTH_SIZE : PEG_COMMAND_SIZE;
    unsigned i;
    if (cmd == NULL || out == NULL || cap < size) {
        return 0;
    }
    if (key != NULL && (key_len < PEG_KEY_MIN || key_len > PEG_KEY_MAX)) {
        return 0;
    }
    memset(out, 0, size);
    put_header(out, PEG_TYPE_COMMAND, (uint16_t)size, cmd->seq, 0, cmd->t_send_ns);
    out[24] = cmd->mode;
    out[25] = (uint8_t)((key != NULL) ? PEG_FLAG_AUTH : 0u);
    for (i = 0; i < 6; i++) {
        put_f64(out + 32 + 8 * i, cmd->wrench[i]);
        put_f64(out + 80 + 8 * i, cmd->start_pose[i]);
    }
    if (key != NULL) {
        uint8_t tag[PEG_SHA256_SIZE];
        command_tag(key, key_len, session, out, tag);
        memcpy(out + PEG_SIGNED_SIZE, tag, PEG_TAG_SIZE);
    }
    seal(out, size);
    return size;
}

size_t peg_encode_state(const peg_state *st, uint8_t *out, size_t cap)
{
    unsigned i;
    if (st == NULL || out == NULL || cap < PEG_STATE_SIZE) {
        return 0;
    }
    memset(out, 0, PEG_STATE_SIZE);
    put_header(out, PEG_TYPE_STATE, (uint16_t)PEG_STATE_SIZE, st->seq, st->echo_seq, st->t_send_ns);
    put64(out + 24, st->t_echo_ns);
    out[32] = st->state;
    out[33] = st->detail;
    put32(out + 36, st->status);
    put32(out + 40, st->period_us);
    put32(out + 44, st->session);
    put64(out + 48, st->time_ns);
    for (i = 0; i < 6; i++) {
        put_f64(out + 56 + 8 * i, st->pose[i]);
        put_f64(out + 104 + 8 * i, st->wrench[i]);
        put_f64(out + 152 + 8 * i, st->applied_wrench[i]);
    }
    put_f64(out + 200, st->penetration_um);
    seal(out, PEG_STATE_SIZE);
    return PEG_STATE_SIZE;
}

int peg_tag_valid(const uint8_t *key, size_t key_len, uint32_t session, const uint8_t *data, size_t len)
{
    uint8_t tag[PEG_SHA256_SIZE];
    uint8_t diff = 0;
    unsigned i;
    if (key == NULL || data == NULL || len != PEG_COMMAND_AUTH_SIZE || key_len < PEG_KEY_MIN ||
        key_len > PEG_KEY_MAX) {
        return 0;
    }
    command_tag(key, key_len, session, data, tag);
    for (i = 0; i < PEG_TAG_SIZE; i++) {
        diff |= (uint8_t)(tag[i] ^ data[PEG_SIGNED_SIZE + i]);
    }
    return diff == 0;
}

int peg_seq_newer(uint32_t seq, uint32_t last)
{
    uint32_t d = seq - last; /* mod 2^32 */
    return d != 0u && d < 0x80000000u;
}

uint32_t peg_next_seq(uint32_t seq)
{
    return (seq >= PEG_MAX_SEQ) ? 1u : seq + 1u;
}
