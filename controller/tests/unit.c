/* Unit tests of the portable core: CRC32, SHA-256/HMAC vectors, the golden packets shared
 * with the Python tests (both directions), every decode error, serial-number arithmetic,
 * and the state machine: session owner, sequence rule, RESET box, clamps and rate limits,
 * watchdog timing, authentication, the controller's own stops, config maxima.
 *
 *   build/unit tests/golden_packets.txt */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "check.h"
#include "peg/core.h"
#include "peg/crc32.h"
#include "peg/sha256.h"
#include "peg/units.h"

int peg_failures = 0;
int peg_checks = 0;

static const uint8_t KEY[32] = {0,  1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11, 12, 13, 14, 15,
                                16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31};
static const peg_addr PC = {0x7F000001u, 40000u};
static const peg_addr OTHER = {0x7F000001u, 40001u};
static const peg_addr FAR = {0x0A000001u, 40000u};
#define MS 1000000ull

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static size_t from_hex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = 0;
    while (hex[0] != '\0' && hex[1] != '\0' && n < cap) {
        int hi = hex_value(hex[0]), lo = hex_value(hex[1]);
        if (hi < 0 || lo < 0) break;
        out[n++] = (uint8_t)(hi * 16 + lo);
        hex += 2;
    }
    return n;
}

/* The packet named name in the golden file (0 when absent). */
static size_t golden(const char *path, const char *name, uint8_t *out, size_t cap)
{
    char line[1024];
    size_t got = 0, name_len = strlen(name);
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        return 0;
    }
    while (fgets(line, sizeof line, f) != NULL) {
        if (strncmp(line, name, name_len) == 0 && line[name_len] == ' ') {
            got = from_hex(line + name_len + 1, out, cap);
            break;
        }
    }
    fclose(f);
    return got;
}

static void test_crc_and_sha(void)
{
    uint8_t out[32], expect[32];
    uint8_t key131[131];
    peg_sha256 s;
    const char *big = "Test Using Larger Than Block-Size Key - Hash Key First";
    CHECK(peg_crc32((const uint8_t *)"123456789", 9) == 0xCBF43926u);
    peg_sha256_init(&s);
    peg_sha256_update(&s, (const uint8_t *)"abc", 3);
    peg_sha256_final(&s, out);
    from_hex("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad", expect, 32);
    CHECK(memcmp(out, expect, 32) == 0);
    /* RFC 4231 test cases 1, 2 and 6 */
    memset(key131, 0x0b, 20);
    peg_hmac_sha256(key131, 20, (const uint8_t *)"Hi ", 3, (const uint8_t *)"There", 5, out);
    from_hex("b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7", expect, 32);
    CHECK(memcmp(out, expect, 32) == 0);
    peg_hmac_sha256((const uint8_t *)"Jefe", 4, (const uint8_t *)"what do ya want for nothing?", 28, NULL, 0,
                    out);
    from_hex("5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843", expect, 32);
    CHECK(memcmp(out, expect, 32) == 0);
    memset(key131, 0xaa, sizeof key131);
    peg_hmac_sha256(key131, sizeof key131, (const uint8_t *)big, strlen(big), NULL, 0, out);
    from_hex("60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54", expect, 32);
    CHECK(memcmp(out, expect, 32) == 0);
}

static const double RUN_WRENCH[6] = {0.5, -0.25, -10.0, 0.01, -0.02, 0.0};

static void test_golden(const char *path)
{
    uint8_t want[256], got[256];
    size_t n;
    peg_command cmd;
    peg_state st;
    static const double pose[6] = {0.1, -0.2, 0.5, 1.0, -2.0, 0.0};
    unsigned i;
    /* Python -> C: decode the golden RUN */
    n = golden(path, "run", want, sizeof want);
    CHECK(n == PEG_COMMAND_SIZE);
    CHECK(peg_decode_command(want, n, &cmd) == PEG_DECODE_OK);
    CHECK(cmd.seq == 7u && cmd.mode == PEG_MODE_RUN && cmd.t_send_ns == 123456789u && !cmd.tagged);
    for (i = 0; i < 6; i++) CHECK(cmd.wrench[i] == RUN_WRENCH[i] && cmd.start_pose[i] == 0.0);
    /* C -> Python: the same bytes back */
    CHECK(peg_encode_command(&cmd, NULL, 0, 0, got, sizeof got) == PEG_COMMAND_SIZE);
    CHECK(memcmp(got, want, n) == 0);
    /* authenticated */
    n = golden(path, "run_auth", want, sizeof want);
    CHECK(n == PEG_COMMAND_AUTH_SIZE);
    CHECK(peg_encode_command(&cmd, KEY, sizeof KEY, 0x01020304u, got, sizeof got) == PEG_COMMAND_AUTH_SIZE);
    CHECK(memcmp(got, want, n) == 0);
    CHECK(peg_decode_command(want, n, &cmd) == PEG_DECODE_OK && cmd.tagged);
    CHECK(peg_tag_valid(KEY, sizeof KEY, 0x01020304u, want, n));
    CHECK(!peg_tag_valid(KEY, sizeof KEY, 0x01020305u, want, n));
    CHECK(peg_encode_command(&cmd, KEY, 8, 0, got, sizeof got) == 0); /* a key too short */
    CHECK(peg_encode_command(&cmd, NULL, 0, 0, got, 131) == 0);     /* a buffer too small */
    /* the state */
    n = golden(path, "state", want, sizeof want);
    CHECK(n == PEG_STATE_SIZE);
    CHECK(peg_decode_state(want, n, &st) == PEG_DECODE_OK);
    CHECK(st.seq == 9u && st.echo_seq == 7u && st.state == PEG_RUNNING && st.status == PEG_STATUS_LIMIT_HIT);
    CHECK(st.period_us == 10000u && st.time_ns == 20000000u && st.t_send_ns == 5u && st.t_echo_ns == 123456789u);
    CHECK(st.penetration_um == 1.5 && st.wrench[2] == 10.0 && st.session == 0u);
    for (i = 0; i < 6; i++) CHECK(st.pose[i] == pose[i] && st.applied_wrench[i] == RUN_WRENCH[i]);
    CHECK(peg_encode_state(&st, got, sizeof got) == PEG_STATE_SIZE && memcmp(got, want, n) == 0);
}

static void reseal(uint8_t *p, size_t n)
{
    uint32_t crc = peg_crc32(p, n - 4);
    p[n - 4] = (uint8_t)crc;
    p[n - 3] = (uint8_t)(crc >> 8);
    p[n - 2] = (uint8_t)(crc >> 16);
    p[n - 1] = (uint8_t)(crc >> 24);
}

static size_t command(uint8_t *out, uint32_t seq, uint8_t mode, const double *wrench, const double *pose,
                      const uint8_t *key, uint32_t session)
{
    peg_command c;
    memset(&c, 0, sizeof c);
    c.seq = seq;
    c.mode = mode;
    if (wrench) memcpy(c.wrench, wrench, sizeof c.wrench);
    if (pose) memcpy(c.start_pose, pose, sizeof c.start_pose);
    return peg_encode_command(&c, key, key ? sizeof KEY : 0, session, out, 256);
}

static void test_decode_errors(void)
{
    uint8_t p[256];
    size_t n = command(p, 3, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    peg_command c;
    CHECK(peg_decode_command(p, 27, &c) == PEG_ERR_SHORT);
    CHECK(peg_decode_command(NULL, 0, &c) == PEG_ERR_SHORT);
    p[0] = 'X';
    CHECK(peg_decode_command(p, n, &c) == PEG_ERR_MAGIC);
    n = command(p, 3, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    p[4] = 2;
    CHECK(peg_decode_command(p, n, &c) == PEG_ERR_VERSION);
    n = command(p, 3, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    p[5] = 2;
    CHECK(peg_decode_command(p, n, &c) == PEG_ERR_TYPE);
    n = command(p, 3, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    CHECK(peg_decode_command(p, n - 1, &c) == PEG_ERR_LENGTH);
    p[6] = 131;
    CHECK(peg_decode_command(p, n, &c) == PEG_ERR_LENGTH);
    n = command(p, 3, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    p[40] ^= 1;
    CHECK(peg_decode_command(p, n, &c) == PEG_ERR_CRC);
    n = command(p, 3, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    p[24] = 9; /* an unknown mode */
    reseal(p, n);
    CHECK(peg_decode_command(p, n, &c) == PEG_ERR_VALUE);
    n = command(p, 3, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    p[25] = 1; /* says "tagged" in 132 bytes */
    reseal(p, n);
    CHECK(peg_decode_command(p, n, &c) == PEG_ERR_VALUE);
    {
        double w[6] = {0, 0, 0, 0, 0, 0};
        w[2] = nan("");
        n = command(p, 3, PEG_MODE_RUN, w, NULL, NULL, 0);
        CHECK(peg_decode_command(p, n, &c) == PEG_ERR_VALUE);
        w[2] = HUGE_VAL;
        n = command(p, 3, PEG_MODE_RUN, w, NULL, NULL, 0);
        CHECK(peg_decode_command(p, n, &c) == PEG_ERR_VALUE);
    }
    CHECK(strcmp(peg_decode_reason(PEG_ERR_CRC), "crc") == 0);
    CHECK(strcmp(peg_decode_reason((peg_decode_result)99), "unknown") == 0);
}

static void test_sequence_numbers(void)
{
    CHECK(peg_seq_newer(5, 4) && !peg_seq_newer(4, 5) && !peg_seq_newer(4, 4));
    CHECK(peg_seq_newer(1, PEG_MAX_SEQ) && !peg_seq_newer(PEG_MAX_SEQ, 1));
    CHECK(peg_next_seq(PEG_MAX_SEQ) == 1u && peg_next_seq(0) == 1u && peg_next_seq(41) == 42u);
}

/* --- the state machine ------------------------------------------------------------------ */
static uint32_t counter_rng(void *ctx)
{
    uint32_t *n = (uint32_t *)ctx;
    *n = *n * 1664525u + 1013904223u;
    return *n;
}

static uint32_t rng_state = 1;
static peg_sensors SENSORS; /* at rest above the hole */
static uint8_t reply_buf[PEG_STATE_SIZE];

static peg_action feed(peg_core *c, const uint8_t *p, size_t n, peg_addr from, uint64_t now)
{
    peg_action a = peg_core_receive(c, p, n, from, now);
    if (a == PEG_DO_MOVE) peg_core_move_done(c, c->start_pose);
    if (a == PEG_DO_RUN) peg_core_period_done(c, &SENSORS);
    if (a != PEG_DO_NOTHING) CHECK(peg_core_reply(c, &SENSORS, now, reply_buf, sizeof reply_buf) == PEG_STATE_SIZE);
    return a;
}

static void reply_state(peg_state *st)
{
    CHECK(peg_decode_state(reply_buf, sizeof reply_buf, st) == PEG_DECODE_OK);
}

static const double START[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0};

/* The defaults with a force scale set (the defaults have none: RESET is refused without one). */
static void test_defaults(peg_config *cfg)
{
    peg_config_defaults(cfg);
    cfg->counts_per_n = 100.0;
    cfg->counts_per_nm = 1000.0;
}

static int same_peer_port(const peg_core *c)
{
    return c->peer.port == PC.port;
}

static void start_running(peg_core *c, const peg_config *cfg, uint32_t *seq, uint64_t *now)
{
    uint8_t p[256];
    size_t n;
    static const double push[6] = {0, 0, -5.0, 0, 0, 0};
    CHECK(peg_core_init(c, cfg, counter_rng, &rng_state) == NULL);
    *seq = 1;
    n = command(p, (*seq)++, PEG_MODE_START_LINK, NULL, NULL, cfg->key_len ? KEY : NULL, 0);
    CHECK(feed(c, p, n, PC, *now) == PEG_DO_REPLY);
    n = command(p, (*seq)++, PEG_MODE_RESET, NULL, START, cfg->key_len ? KEY : NULL, c->session);
    *now += 10 * MS;
    CHECK(feed(c, p, n, PC, *now) == PEG_DO_MOVE && c->state == PEG_READY);
    n = command(p, (*seq)++, PEG_MODE_RUN, push, NULL, cfg->key_len ? KEY : NULL, c->session);
    *now += 10 * MS;
    CHECK(feed(c, p, n, PC, *now) == PEG_DO_RUN && c->state == PEG_RUNNING);
}

static void test_episode_and_session_owner(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    uint8_t p[256];
    size_t n;
    uint32_t seq;
    uint64_t now = 1000 * MS;
    static const double big[6] = {0, 0, -1000.0, 0, 0, 0};
    test_defaults(&cfg);
    start_running(&c, &cfg, &seq, &now);
    reply_state(&st);
    CHECK(st.state == PEG_RUNNING && st.echo_seq == seq - 1 && st.session == c.session && st.session != 0u);
    CHECK(st.time_ns == 10u * MS && st.applied_wrench[2] == -5.0 && st.period_us == 10000u);
    /* a newcomer: START_LINK refused (readable), its RUN dropped, its SAFE_STOP honoured */
    n = command(p, 500, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + 1 * MS) == PEG_DO_REPLY);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_REFUSED) && c.counts.start_link_refused == 1u && same_peer_port(&c));
    n = command(p, 501, PEG_MODE_RUN, big, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + 2 * MS) == PEG_DO_NOTHING && c.counts.foreign == 1u);
    n = command(p, 1, PEG_MODE_RUN, big, NULL, NULL, 0);
    CHECK(feed(&c, p, n, FAR, now + 2 * MS) == PEG_DO_NOTHING && c.counts.foreign == 2u); /* not the PC's address */
    CHECK(c.reference[2] == -5.0);
    /* the owner's 10x command: clamped to the controller's limit, rate-limited on the way */
    n = command(p, seq++, PEG_MODE_RUN, big, NULL, NULL, 0);
    now += 10 * MS;
    CHECK(feed(&c, p, n, PC, now) == PEG_DO_RUN);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_LIMIT_HIT) && c.reference[2] == -5.0 - 50.0);
    n = command(p, seq++, PEG_MODE_RUN, big, NULL, NULL, 0);
    now += 10 * MS;
    feed(&c, p, n, PC, now);
    CHECK(c.reference[2] == -cfg.max_force_n && c.counts.limit_hit == 2u);
    /* towards zero at once */
    n = command(p, seq++, PEG_MODE_RUN, NULL, NULL, NULL, 0);
    now += 10 * MS;
    feed(&c, p, n, PC, now);
    CHECK(c.reference[2] == 0.0);
    /* duplicates and old commands are dropped */
    CHECK(feed(&c, p, n, PC, now + 1 * MS) == PEG_DO_NOTHING && c.counts.old_seq == 1u);
    /* a stop from any sender */
    n = command(p, 7, PEG_MODE_SAFE_STOP, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + 2 * MS) == PEG_DO_REPLY && c.state == PEG_SAFE_STOPPED);
    CHECK(c.counts.foreign_safe_stop == 1u);
    n = command(p, seq++, PEG_MODE_RUN, big, NULL, NULL, 0);
    feed(&c, p, n, PC, now + 3 * MS);
    CHECK(c.state == PEG_SAFE_STOPPED && c.reference[2] == 0.0 && c.counts.run_refused == 1u);
    /* safe-stopped, the session is still its owner's: another sender may link only once the
     * owner has been silent for the session timeout */
    n = command(p, 900, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + 3 * MS + 30 * MS) == PEG_DO_REPLY);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_REFUSED) && c.peer.port == PC.port);
    n = command(p, 901, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + 3 * MS + 2000 * MS) == PEG_DO_REPLY);
    reply_state(&st);
    CHECK(!(st.status & PEG_STATUS_REFUSED) && c.peer.port == OTHER.port);
}

static void test_watchdog_timing(void)
{
    peg_core c;
    peg_config cfg;
    uint32_t seq;
    uint64_t now = 5000 * MS, last;
    test_defaults(&cfg);
    start_running(&c, &cfg, &seq, &now);
    last = c.last_cmd_ns;
    CHECK(peg_core_watchdog_deadline(&c) == last + 30 * MS);
    CHECK(peg_core_poll(&c, last + 30 * MS - 1) == 0 && c.state == PEG_RUNNING && c.reference[2] == -5.0);
    CHECK(peg_core_poll(&c, last + 30 * MS) == 1 && c.state == PEG_WATCHDOG_HOLD && c.reference[2] == 0.0);
    CHECK(peg_core_poll(&c, last + 31 * MS) == 0 && c.counts.watchdog_trips == 1u);
    CHECK(peg_core_watchdog_deadline(&c) == 0u);
    /* the session is forgotten after session_timeout_ms */
    peg_core_poll(&c, last + 2000 * MS);
    CHECK(!c.linked && c.state == PEG_WATCHDOG_HOLD && c.counts.session_timeouts == 1u);
}

static void test_a_resent_reset_continues_the_same_move(void)
{
    peg_core c;
    peg_config cfg;
    uint8_t p[256];
    size_t n;
    uint64_t now = 100 * MS;
    static const double other[6] = {0.5, 0.0, 1.0, 0.0, 0.0, 0.0};
    test_defaults(&cfg);
    CHECK(peg_core_init(&c, &cfg, counter_rng, &rng_state) == NULL);
    n = command(p, 1, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now);
    n = command(p, 2, PEG_MODE_RESET, NULL, START, NULL, 0);
    CHECK(peg_core_receive(&c, p, n, PC, now + MS) == PEG_DO_MOVE && c.state == PEG_MOVING);
    n = command(p, 3, PEG_MODE_RESET, NULL, START, NULL, 0); /* resent while moving */
    CHECK(peg_core_receive(&c, p, n, PC, now + 11 * MS) == PEG_DO_REPLY && c.state == PEG_MOVING);
    peg_core_move_done(&c, START);
    n = command(p, 4, PEG_MODE_RESET, NULL, START, NULL, 0); /* resent once there */
    CHECK(peg_core_receive(&c, p, n, PC, now + 21 * MS) == PEG_DO_REPLY && c.state == PEG_READY);
    n = command(p, 5, PEG_MODE_RESET, NULL, other, NULL, 0); /* another target: a new move */
    CHECK(peg_core_receive(&c, p, n, PC, now + 31 * MS) == PEG_DO_MOVE && c.state == PEG_MOVING);
}

static void test_reset_box_and_sequence_wrap(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    uint8_t p[256];
    size_t n;
    uint32_t seq, i;
    uint64_t now = 100 * MS;
    double far_pose[6] = {0.0, 0.0, 500.0, 0.0, 0.0, 0.0};
    test_defaults(&cfg);
    start_running(&c, &cfg, &seq, &now);
    n = command(p, seq++, PEG_MODE_RESET, NULL, far_pose, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_REPLY);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_LIMIT_HIT) && st.state == PEG_HOLDING && c.counts.reset_refused == 1u);
    CHECK(!(st.status & PEG_STATUS_AT_START) && c.start_pose[2] == 1.0);
    far_pose[2] = 1.0;
    far_pose[0] = 1e6;
    n = command(p, seq++, PEG_MODE_RESET, NULL, far_pose, NULL, 0);
    feed(&c, p, n, PC, now + 2 * MS);
    CHECK(c.counts.reset_refused == 2u);
    /* through the wrap: 2^32 - 3 ... 2^32 - 1, 1, 2 */
    c.last_cmd_seq = PEG_MAX_SEQ - 3u;
    c.reply_seq = PEG_MAX_SEQ - 2u;
    seq = PEG_MAX_SEQ - 2u;
    n = command(p, seq, PEG_MODE_RESET, NULL, START, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + 3 * MS) == PEG_DO_MOVE);
    for (i = 0; i < 5; i++) {
        seq = peg_next_seq(seq);
        n = command(p, seq, PEG_MODE_RUN, NULL, NULL, NULL, 0);
        CHECK(feed(&c, p, n, PC, now + (4 + i) * MS) == PEG_DO_RUN);
        reply_state(&st);
        CHECK(st.echo_seq == seq);
    }
    CHECK(seq == 3u && st.seq == 4u && c.counts.old_seq == 0u);
}

static void test_authentication(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    uint8_t p[256];
    size_t n;
    uint32_t seq, old_session;
    uint64_t now = 100 * MS;
    static const double big[6] = {0, 0, -100.0, 0, 0, 0};
    test_defaults(&cfg);
    memcpy(cfg.key, KEY, sizeof KEY);
    cfg.key_len = sizeof KEY;
    start_running(&c, &cfg, &seq, &now);
    reply_state(&st);
    CHECK(st.status & PEG_STATUS_AUTH_REQUIRED);
    /* untagged, wrong session, wrong key: dropped */
    n = command(p, seq + 5, PEG_MODE_RUN, big, NULL, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_NOTHING);
    n = command(p, seq + 6, PEG_MODE_RUN, big, NULL, KEY, c.session + 1u);
    CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_NOTHING);
    CHECK(c.counts.auth_failed == 2u && c.reference[2] == -5.0);
    /* a START_LINK without the key: answered REFUSED | AUTH_FAILED, nothing changes */
    old_session = c.session;
    n = command(p, 1, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + MS) == PEG_DO_REPLY);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_REFUSED) && (st.status & PEG_STATUS_AUTH_FAILED) && c.session == old_session);
    /* a SAFE_STOP needs no key */
    n = command(p, 2, PEG_MODE_SAFE_STOP, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + MS) == PEG_DO_REPLY && c.state == PEG_SAFE_STOPPED);
    /* a new session: a command recorded in the old one is worthless */
    n = command(p, seq + 50, PEG_MODE_RUN, big, NULL, KEY, old_session);
    start_running(&c, &cfg, &seq, &now);
    CHECK(c.session != old_session);
    CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_NOTHING && c.counts.auth_failed == 1u);
}

static void test_controller_stops(void)
{
    peg_core c;
    peg_config cfg;
    uint32_t seq;
    uint64_t now = 100 * MS;
    peg_sensors s = SENSORS;
    test_defaults(&cfg);
    start_running(&c, &cfg, &seq, &now);
    s.pose[0] = 60.0; /* outside the box */
    peg_core_period_done(&c, &s);
    CHECK(c.state == PEG_FAULT && c.reference[2] == 0.0);
    start_running(&c, &cfg, &seq, &now);
    s = SENSORS;
    s.pose[3] = 12.0; /* tilted 12 deg */
    peg_core_period_done(&c, &s);
    CHECK(c.state == PEG_FAULT);
    start_running(&c, &cfg, &seq, &now);
    s = SENSORS;
    s.wrench[2] = 90.0; /* measured force above the stop */
    peg_core_period_done(&c, &s);
    CHECK(c.state == PEG_FAULT);
    start_running(&c, &cfg, &seq, &now);
    s = SENSORS;
    s.pose[1] = nan(""); /* a failed measurement */
    CHECK(peg_core_reply(&c, &s, now, reply_buf, sizeof reply_buf) == PEG_STATE_SIZE);
    {
        peg_state st;
        reply_state(&st);
        CHECK(st.state == PEG_FAULT && (st.status & PEG_STATUS_FAULT) && st.pose[1] == 0.0);
    }
    /* the e-stop zeroes the reference at once, latches SAFE_STOPPED, refuses RUN and RESET */
    start_running(&c, &cfg, &seq, &now);
    peg_core_robot_status(&c, 1, 1, 0);
    CHECK(c.reference[2] == 0.0 && c.state == PEG_SAFE_STOPPED && !peg_core_force_control(&c));
    {
        uint8_t p[256];
        size_t n = command(p, seq++, PEG_MODE_RUN, NULL, NULL, NULL, 0);
        CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_REPLY && c.counts.refused_estop == 1u);
        CHECK(c.reference[2] == 0.0);
        n = command(p, seq++, PEG_MODE_RESET, NULL, START, NULL, 0);
        CHECK(feed(&c, p, n, PC, now + 2 * MS) == PEG_DO_REPLY && c.state == PEG_SAFE_STOPPED);
    }
}

static void test_config_maxima(void)
{
    peg_config cfg;
    peg_core c;
    peg_config_defaults(&cfg);
    CHECK(peg_config_check(&cfg) == NULL);
    cfg.max_force_n = 100.0;
    CHECK(peg_config_check(&cfg) != NULL && strcmp(peg_config_check(&cfg), "max_force_n") == 0);
    CHECK(peg_core_init(&c, &cfg, counter_rng, &rng_state) != NULL && c.state == PEG_IDLE);
    peg_config_defaults(&cfg);
    cfg.max_torque_nm = 17.0;
    CHECK(strcmp(peg_config_check(&cfg), "max_torque_nm") == 0);
    peg_config_defaults(&cfg);
    cfg.workspace_xy_mm = nan("");
    CHECK(strcmp(peg_config_check(&cfg), "workspace_xy_mm") == 0);
    peg_config_defaults(&cfg);
    cfg.watchdog_periods = 0;
    CHECK(strcmp(peg_config_check(&cfg), "watchdog_periods") == 0);
    peg_config_defaults(&cfg);
    cfg.key_len = 8;
    CHECK(strcmp(peg_config_check(&cfg), "key_len") == 0);
    peg_config_defaults(&cfg);
    cfg.workspace_z_max_mm = cfg.workspace_z_min_mm;
    CHECK(strcmp(peg_config_check(&cfg), "workspace_z_max_mm") == 0);
}

static void test_configure(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    uint8_t p[256];
    size_t n;
    uint32_t seq;
    uint64_t now = 100 * MS;
    double w[6], pose[6];
    test_defaults(&cfg);
    start_running(&c, &cfg, &seq, &now);
    CHECK(c.reference[2] == -5.0);
    /* lower limits: accepted, and the present reference is clamped at once */
    w[0] = 2.0; w[1] = 1.0; w[2] = 100.0; w[3] = 10.0; w[4] = 20.0; w[5] = 5.0;
    pose[0] = -10.0; pose[1] = 10.0; pose[2] = 30.0; pose[3] = 3.0; pose[4] = 0.0; pose[5] = 0.0;
    n = command(p, seq++, PEG_MODE_CONFIGURE, w, pose, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_REPLY);
    reply_state(&st);
    CHECK(!(st.status & PEG_STATUS_CONFIG_REFUSED) && st.detail == 0 && c.cfg.max_force_n == 2.0);
    CHECK(c.reference[2] == -2.0 && c.cfg.workspace_z_max_mm == 10.0 && c.counts.configure == 1u);
    /* a setting above its maximum: refused, named by index, nothing changed */
    w[5] = 45.0; /* max_tilt_deg */
    n = command(p, seq++, PEG_MODE_CONFIGURE, w, pose, NULL, 0);
    feed(&c, p, n, PC, now + 2 * MS);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_CONFIG_REFUSED) && st.detail == 6u && c.cfg.max_tilt_deg == 5.0);
    CHECK(strcmp(peg_config_fields[st.detail - 1], "max_tilt_deg") == 0 && c.counts.config_refused == 1u);
    w[5] = 5.0;
    pose[0] = -31.0; /* workspace_z_min_mm below its minimum */
    n = command(p, seq++, PEG_MODE_CONFIGURE, w, pose, NULL, 0);
    feed(&c, p, n, PC, now + 3 * MS);
    reply_state(&st);
    CHECK(st.detail == 7u);
    pose[0] = -10.0;
    pose[4] = 1.0; /* an unused slot set */
    n = command(p, seq++, PEG_MODE_CONFIGURE, w, pose, NULL, 0);
    feed(&c, p, n, PC, now + 4 * MS);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_CONFIG_REFUSED) && st.detail == PEG_CONFIG_FIELDS);
    /* the next answer carries no detail */
    n = command(p, seq++, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now + 5 * MS);
    reply_state(&st);
    CHECK(st.detail == 0 && !(st.status & PEG_STATUS_CONFIG_REFUSED));
    CHECK(peg_config_field_index("max_measured_torque_nm") == 10u && peg_config_field_index("period_us") == 0u);
}

static void test_units(void)
{
    int bad = 0;
    CHECK(peg_to_counts(1.2345675, PEG_UM_PER_MM, &bad) == 1235 && !bad);  /* mm -> µm, rounded */
    CHECK(peg_to_counts(-1.2345, PEG_UM_PER_MM, &bad) == -1235 && !bad);   /* half away from zero */
    CHECK(peg_to_counts(-2.00004, PEG_TENTH_MDEG_PER_DEG, &bad) == -20000 && !bad);
    CHECK(peg_to_counts(-10.0, 100.0, &bad) == -1000 && !bad);
    CHECK(peg_to_counts(1e12, PEG_UM_PER_MM, &bad) == 2147483647 && bad);
    bad = 0;
    CHECK(peg_to_counts(-1e12, PEG_UM_PER_MM, &bad) == -2147483647 && bad);
    bad = 0;
    CHECK(peg_to_counts(nan(""), 1.0, &bad) == 0 && bad);
    CHECK(peg_from_counts(-20000, PEG_TENTH_MDEG_PER_DEG) == -2.0);
    CHECK(peg_from_counts(peg_to_counts(0.0005, PEG_UM_PER_MM, NULL), PEG_UM_PER_MM) == 0.001);
}

/* --- the rules a controller on a real robot needs (each failed on the earlier core) -------- */
static double norm3v(const double *v)
{
    return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

static void test_session_rules(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    uint8_t p[256];
    size_t n;
    uint32_t seq, session;
    uint64_t now = 100 * MS;
    static const double push[6] = {0, 0, -40.0, 0, 0, 0};
    test_defaults(&cfg);
    /* a SAFE_STOP with no link is honoured and answered */
    CHECK(peg_core_init(&c, &cfg, counter_rng, &rng_state) == NULL);
    n = command(p, 3, PEG_MODE_SAFE_STOP, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now) == PEG_DO_REPLY && c.state == PEG_SAFE_STOPPED);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_SAFE_STOPPED) && c.counts.stops_unlinked == 1u && !c.linked);
    /* a foreign SAFE_STOP then a foreign START_LINK mid-episode: the session stays the owner's */
    start_running(&c, &cfg, &seq, &now);
    session = c.session;
    n = command(p, 77, PEG_MODE_SAFE_STOP, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + 1 * MS) == PEG_DO_REPLY && c.state == PEG_SAFE_STOPPED);
    n = command(p, 78, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, OTHER, now + 41 * MS) == PEG_DO_REPLY);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_REFUSED) && same_peer_port(&c) && c.session == session);
    n = command(p, seq++, PEG_MODE_RESET, NULL, START, NULL, 0); /* the owner goes on */
    CHECK(feed(&c, p, n, PC, now + 42 * MS) == PEG_DO_MOVE && c.state == PEG_READY);
    /* the owner's START_LINK replayed or duplicated while live: dropped, the session kept */
    n = command(p, 1, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + 43 * MS) == PEG_DO_NOTHING && c.session == session);
    CHECK(c.state == PEG_READY && c.counts.old_seq == 1u);
    n = command(p, seq++, PEG_MODE_START_LINK, NULL, NULL, NULL, 0); /* a newer one: a new session */
    CHECK(feed(&c, p, n, PC, now + 44 * MS) == PEG_DO_REPLY && c.session != session);
    /* with a key: an untagged SAFE_STOP from the owner's port 2^31 - 1 ahead is honoured but
     * moves no sequence state, so the owner's next tagged command is taken */
    memcpy(cfg.key, KEY, sizeof KEY);
    cfg.key_len = sizeof KEY;
    start_running(&c, &cfg, &seq, &now);
    n = command(p, seq + 0x7FFFFFFEu, PEG_MODE_SAFE_STOP, NULL, NULL, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_REPLY && c.state == PEG_SAFE_STOPPED);
    CHECK(c.last_cmd_seq == seq - 1u && c.counts.stops_untracked == 1u);
    n = command(p, seq++, PEG_MODE_RESET, NULL, START, KEY, c.session);
    CHECK(feed(&c, p, n, PC, now + 2 * MS) == PEG_DO_MOVE && c.state == PEG_READY);
    cfg.key_len = 0;
    /* the session timeout is never below the watchdog time, and it zeroes the reference */
    cfg.session_timeout_ms = 20u;
    CHECK(strcmp(peg_config_check(&cfg), "session_timeout_ms") == 0);
    cfg.session_timeout_ms = 30u;
    CHECK(peg_config_check(&cfg) == NULL);
    start_running(&c, &cfg, &seq, &now);
    n = command(p, seq++, PEG_MODE_RUN, push, NULL, NULL, 0);
    feed(&c, p, n, PC, now + 10 * MS);
    CHECK(c.reference[2] < -40.0 + 1e-9 && c.reference[2] > -41.0);
    CHECK(peg_core_poll(&c, c.last_cmd_ns + 30 * MS) == 1 && c.reference[2] == 0.0 && !c.linked);
    CHECK(c.state == PEG_WATCHDOG_HOLD && c.counts.session_timeouts == 1u);
    start_running(&c, &cfg, &seq, &now);
    n = command(p, seq++, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now + 10 * MS);
    c.reference[2] = -40.0; /* whatever a platform left: the timeout zeroes it */
    CHECK(peg_core_poll(&c, c.last_cmd_ns + 30 * MS) == 1 && c.reference[2] == 0.0 && c.state == PEG_IDLE);
}

static void test_stops_end_force_control(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    peg_sensors s;
    uint8_t p[256];
    size_t n;
    uint32_t seq;
    uint64_t now = 100 * MS;
    static const uint8_t modes[3] = {PEG_MODE_HOLD, PEG_MODE_SAFE_STOP, PEG_MODE_STOP_LINK};
    unsigned i;
    test_defaults(&cfg);
    for (i = 0; i < 3; i++) {
        start_running(&c, &cfg, &seq, &now);
        CHECK(peg_core_force_control(&c));
        n = command(p, seq++, modes[i], NULL, NULL, NULL, 0);
        feed(&c, p, n, PC, now + MS);
        CHECK(!peg_core_force_control(&c) && c.reference[2] == 0.0);
    }
    start_running(&c, &cfg, &seq, &now);
    peg_core_poll(&c, c.last_cmd_ns + 30 * MS);
    CHECK(c.state == PEG_WATCHDOG_HOLD && !peg_core_force_control(&c));
    /* a failed force reference faults, and the reply names why */
    start_running(&c, &cfg, &seq, &now);
    peg_core_fault(&c, PEG_FAULT_REFERENCE);
    CHECK(c.state == PEG_FAULT && !peg_core_force_control(&c) && c.reference[2] == 0.0);
    n = command(p, seq++, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now + MS);
    reply_state(&st);
    CHECK(st.state == PEG_FAULT && st.detail == PEG_FAULT_REFERENCE);
    CHECK(strcmp(peg_fault_name(st.detail), "reference") == 0 && strcmp(peg_fault_name(99), "?") == 0);
    /* the checks run in READY too, not only RUNNING */
    CHECK(peg_core_init(&c, &cfg, counter_rng, &rng_state) == NULL);
    n = command(p, 1, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now);
    n = command(p, 2, PEG_MODE_RESET, NULL, START, NULL, 0);
    feed(&c, p, n, PC, now + MS);
    CHECK(c.state == PEG_READY);
    s = SENSORS;
    s.wrench[0] = 80.0; /* a collision while waiting for the first RUN */
    peg_core_period_done(&c, &s);
    CHECK(c.state == PEG_FAULT && c.fault == PEG_FAULT_MEASURED_FORCE);
    /* a failed sense outside RUN: SENSOR_FAULT, zeros, never a valid-looking pose */
    CHECK(peg_core_init(&c, &cfg, counter_rng, &rng_state) == NULL);
    n = command(p, 1, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    CHECK(peg_core_receive(&c, p, n, PC, now) == PEG_DO_REPLY);
    s = SENSORS;
    s.pose[0] = 3.0;
    s.fault = 1;
    CHECK(peg_core_reply(&c, &s, now, reply_buf, sizeof reply_buf) == PEG_STATE_SIZE);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_SENSOR_FAULT) && st.pose[0] == 0.0 && st.state == PEG_FAULT);
    CHECK(st.detail == PEG_FAULT_SENSOR);
}

static void test_reset_moves(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    uint8_t p[256];
    size_t n;
    uint64_t now = 100 * MS;
    static const double other[6] = {0.5, 0.0, 1.0, 0.0, 0.0, 0.0};
    double bad[6] = {0.0, 0.0, 1.0, 179.0, 89.0, 1e9};
    test_defaults(&cfg);
    CHECK(peg_core_init(&c, &cfg, counter_rng, &rng_state) == NULL);
    n = command(p, 1, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now);
    /* a new target mid-move restarts the move; the old move ending elsewhere is no READY */
    n = command(p, 2, PEG_MODE_RESET, NULL, START, NULL, 0);
    CHECK(peg_core_receive(&c, p, n, PC, now + MS) == PEG_DO_MOVE);
    n = command(p, 3, PEG_MODE_RESET, NULL, other, NULL, 0);
    CHECK(peg_core_receive(&c, p, n, PC, now + 2 * MS) == PEG_DO_MOVE && c.start_pose[0] == 0.5);
    peg_core_move_done(&c, START);
    CHECK(c.state == PEG_FAULT && c.fault == PEG_FAULT_OFF_TARGET);
    n = command(p, 4, PEG_MODE_RESET, NULL, other, NULL, 0); /* RESET clears it */
    CHECK(peg_core_receive(&c, p, n, PC, now + 3 * MS) == PEG_DO_MOVE && c.state == PEG_MOVING);
    peg_core_move_done(&c, other);
    CHECK(c.state == PEG_READY && c.fault == PEG_FAULT_NONE);
    /* an orientation far from the nominal is refused like a target outside the box */
    n = command(p, 5, PEG_MODE_RESET, NULL, bad, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + 4 * MS) == PEG_DO_REPLY && c.state == PEG_HOLDING);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_LIMIT_HIT) && c.counts.reset_refused == 1u);
    bad[3] = 0.0; bad[4] = 0.0; bad[5] = 95.0;
    n = command(p, 6, PEG_MODE_RESET, NULL, bad, NULL, 0);
    feed(&c, p, n, PC, now + 5 * MS);
    CHECK(c.counts.reset_refused == 2u);
    bad[3] = 5.0; bad[4] = -5.0; bad[5] = 45.0;
    n = command(p, 7, PEG_MODE_RESET, NULL, bad, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + 6 * MS) == PEG_DO_MOVE && c.state == PEG_READY);
}

static void test_norm_clamp_and_zero_target(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    uint8_t p[256];
    size_t n;
    uint32_t seq, i;
    uint64_t now = 100 * MS;
    static const double corner[6] = {78.45, 78.45, 78.45, 10.0, 10.0, 10.0};
    static const double up[6] = {0, 0, 78.45, 0, 0, 0};
    test_defaults(&cfg);
    start_running(&c, &cfg, &seq, &now);
    for (i = 0; i < 6; i++) {
        n = command(p, seq++, PEG_MODE_RUN, corner, NULL, NULL, 0);
        now += 10 * MS;
        feed(&c, p, n, PC, now);
        CHECK(norm3v(c.reference) <= cfg.max_force_n * (1.0 + 1e-12));
        CHECK(norm3v(c.reference + 3) <= cfg.max_torque_nm * (1.0 + 1e-12));
    }
    CHECK(fabs(norm3v(c.reference) - cfg.max_force_n) < 1e-9 && c.limit_hit);
    /* after a positive reference, a zero target is zero at once (not a crossing) */
    for (i = 0; i < 3; i++) {
        n = command(p, seq++, PEG_MODE_RUN, up, NULL, NULL, 0);
        now += 10 * MS;
        feed(&c, p, n, PC, now);
    }
    CHECK(c.reference[2] == 78.45);
    n = command(p, seq++, PEG_MODE_RUN, NULL, NULL, NULL, 0);
    now += 10 * MS;
    feed(&c, p, n, PC, now);
    reply_state(&st);
    CHECK(c.reference[2] == 0.0 && !(st.status & PEG_STATUS_LIMIT_HIT));
}

static void test_robot_status(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    uint8_t p[256];
    size_t n;
    uint32_t seq;
    uint64_t now = 100 * MS;
    test_defaults(&cfg);
    start_running(&c, &cfg, &seq, &now);
    peg_core_robot_status(&c, 0, 0, 0); /* servo power lost while running */
    CHECK(c.state == PEG_FAULT && c.fault == PEG_FAULT_SERVO_OFF && c.reference[2] == 0.0);
    n = command(p, seq++, PEG_MODE_RESET, NULL, START, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_REPLY && c.state == PEG_FAULT); /* refused */
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_SERVO_OFF) && st.detail == PEG_FAULT_SERVO_OFF);
    peg_core_robot_status(&c, 0, 1, 0);
    n = command(p, seq++, PEG_MODE_RESET, NULL, START, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + 2 * MS) == PEG_DO_MOVE && c.state == PEG_READY);
    peg_core_robot_status(&c, 0, 1, 1);
    CHECK(c.state == PEG_FAULT && c.fault == PEG_FAULT_ALARM);
    n = command(p, seq++, PEG_MODE_HOLD, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now + 3 * MS);
    reply_state(&st);
    CHECK((st.status & PEG_STATUS_ALARM) && !(st.status & PEG_STATUS_SERVO_OFF));
    /* idle with the servo off: reported, nothing latched */
    CHECK(peg_core_init(&c, &cfg, counter_rng, &rng_state) == NULL);
    peg_core_robot_status(&c, 0, 0, 0);
    n = command(p, 1, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now);
    reply_state(&st);
    CHECK(st.state == PEG_HOLDING && (st.status & PEG_STATUS_SERVO_OFF));
}

static void test_force_scale(void)
{
    peg_core c;
    peg_config cfg;
    peg_state st;
    peg_sensors s;
    uint8_t p[256];
    size_t n;
    uint32_t seq, i;
    uint64_t now = 100 * MS;
    static const double big[6] = {0, 0, -100.0, 0, 0, 2.0};
    static const double push[6] = {0, 0, -10.0, 0, 0, 0};
    /* no scale: RESET refused, the reply names it */
    peg_config_defaults(&cfg);
    CHECK(cfg.counts_per_n == 0.0 && peg_config_check(&cfg) == NULL);
    CHECK(peg_core_init(&c, &cfg, counter_rng, &rng_state) == NULL);
    n = command(p, 1, PEG_MODE_START_LINK, NULL, NULL, NULL, 0);
    feed(&c, p, n, PC, now);
    n = command(p, 2, PEG_MODE_RESET, NULL, START, NULL, 0);
    CHECK(feed(&c, p, n, PC, now + MS) == PEG_DO_REPLY && c.state == PEG_FAULT);
    reply_state(&st);
    CHECK(st.detail == PEG_FAULT_FORCE_SCALE && strcmp(peg_fault_name(st.detail), "force_scale") == 0);
    cfg.counts_per_n = -1.0;
    CHECK(strcmp(peg_config_check(&cfg), "counts_per_n") == 0);
    cfg.counts_per_n = 100.0;
    cfg.counts_per_nm = 1e9;
    CHECK(strcmp(peg_config_check(&cfg), "counts_per_nm") == 0);
    /* commissioning: force control with a provisional scale, capped at a few newtons */
    peg_config_defaults(&cfg);
    cfg.commissioning = 1;
    start_running(&c, &cfg, &seq, &now);
    for (i = 0; i < 3; i++) {
        n = command(p, seq++, PEG_MODE_RUN, big, NULL, NULL, 0);
        now += 10 * MS;
        feed(&c, p, n, PC, now);
    }
    reply_state(&st);
    CHECK(fabs(norm3v(c.reference) - PEG_COMMISSIONING_MAX_FORCE_N) < 1e-9);
    CHECK(norm3v(c.reference + 3) <= PEG_COMMISSIONING_MAX_TORQUE_NM + 1e-12);
    CHECK((st.status & PEG_STATUS_COMMISSIONING) && (st.status & PEG_STATUS_LIMIT_HIT));
    /* the run-time check: settled against a steady push, the measured Fz balances it */
    test_defaults(&cfg);
    start_running(&c, &cfg, &seq, &now);
    s = SENSORS;
    s.wrench[2] = 10.0;
    for (i = 0; i < 30; i++) {
        peg_action a;
        n = command(p, seq++, PEG_MODE_RUN, push, NULL, NULL, 0);
        now += 10 * MS;
        a = peg_core_receive(&c, p, n, PC, now);
        CHECK(a == PEG_DO_RUN);
        peg_core_period_done(&c, &s);
    }
    CHECK(c.state == PEG_RUNNING);
    s.wrench[2] = 2.0; /* the sensor reads a fifth of it: a scale that differs */
    for (i = 0; i < 30 && c.state == PEG_RUNNING; i++) {
        n = command(p, seq++, PEG_MODE_RUN, push, NULL, NULL, 0);
        now += 10 * MS;
        peg_core_receive(&c, p, n, PC, now);
        peg_core_period_done(&c, &s);
    }
    CHECK(c.state == PEG_FAULT && c.fault == PEG_FAULT_FORCE_DISAGREES && i <= PEG_AGREE_PERIODS);
    /* moving, the same reading is no disagreement (the push is still accelerating it) */
    start_running(&c, &cfg, &seq, &now);
    s = SENSORS;
    s.wrench[2] = 2.0;
    for (i = 0; i < 30; i++) {
        n = command(p, seq++, PEG_MODE_RUN, push, NULL, NULL, 0);
        now += 10 * MS;
        peg_core_receive(&c, p, n, PC, now);
        s.pose[2] = 1.0 - 0.01 * (double)i; /* 1 mm/s down */
        peg_core_period_done(&c, &s);
    }
    CHECK(c.state == PEG_RUNNING);
}

/* The orientation helpers of the MotoPlus layer: R = Rz(rz) Ry(ry) Rx(rx) (Yaskawa's MP_COORD
 * angles), and the protocol's roll, pitch, yaw composed with the taught nominal tool. */
static int near3(const double a[3], const double b[3], double tol)
{
    return fabs(a[0] - b[0]) <= tol && fabs(a[1] - b[1]) <= tol && fabs(a[2] - b[2]) <= tol;
}

static void test_orientation_helpers(void)
{
    static const double down[3] = {180.0, 0.0, 0.0};
    static const double other[3] = {170.0, 8.0, -35.0};
    double m[9], m2[9], back[3], tool[3], rel[3], a[3];
    int i;
    {
        static const double e[3] = {30.0, -20.0, 45.0};
        peg_rpy_to_matrix(e, m);
        CHECK(fabs(m[6] - sin(20.0 * 3.14159265358979323846 / 180.0)) < 1e-12); /* -sin(ry) */
        peg_matrix_to_rpy(m, back);
        CHECK(near3(back, e, 1e-9));
    }
    {   /* no rotation from nominal: the tool is the nominal (rx 180 and -180 are one rotation) */
        static const double zero[3] = {0.0, 0.0, 0.0};
        peg_tool_from_relative(zero, down, tool);
        CHECK(fabs(fabs(tool[0]) - 180.0) < 1e-9 && fabs(tool[1]) < 1e-9 && fabs(tool[2]) < 1e-9);
    }
    {   /* composed about the hole's (fixed) axes, not added: with the tool down, a roll of 5 is
         * rx 185 = -175, a pitch of 5 is ry 5 and a yaw of 30 is rz 30; from another nominal
         * the sum of the angles is not the composition */
        static const double yaw[3] = {0.0, 0.0, 30.0}, roll[3] = {5.0, 0.0, 0.0}, pitch[3] = {0.0, 5.0, 0.0};
        peg_tool_from_relative(yaw, down, tool);
        CHECK(fabs(fabs(tool[0]) - 180.0) < 1e-9 && fabs(tool[1]) < 1e-9 && fabs(tool[2] - 30.0) < 1e-9);
        peg_tool_from_relative(roll, down, tool);
        CHECK(fabs(tool[0] + 175.0) < 1e-9 && fabs(tool[1]) < 1e-9 && fabs(tool[2]) < 1e-9);
        peg_tool_from_relative(pitch, down, tool);
        CHECK(fabs(fabs(tool[0]) - 180.0) < 1e-9 && fabs(tool[1] - 5.0) < 1e-9 && fabs(tool[2]) < 1e-9);
        peg_tool_from_relative(roll, other, tool);
        a[0] = other[0] + 5.0;
        a[1] = other[1];
        a[2] = other[2];
        CHECK(!near3(tool, a, 1e-3));
        peg_rpy_to_matrix(roll, m); /* R(roll) R(nominal) */
        peg_rpy_to_matrix(other, m2);
        peg_matrix_mul(m, m2, m2);
        peg_matrix_to_rpy(m2, back);
        CHECK(near3(back, tool, 1e-9));
    }
    for (i = 0; i < 50; i++) { /* the round trip over the RESET range (tilt 10 deg, yaw 90 deg) */
        a[0] = -10.0 + 0.4 * i;
        a[1] = 10.0 - 0.37 * i;
        a[2] = -90.0 + 3.6 * i;
        peg_tool_from_relative(a, down, tool);
        peg_relative_from_tool(tool, down, rel);
        CHECK(near3(rel, a, 1e-9));
        peg_tool_from_relative(a, other, tool);
        peg_relative_from_tool(tool, other, rel);
        CHECK(near3(rel, a, 1e-9));
    }
    {   /* gimbal lock (ry 90): a rotation that gives the same matrix back */
        static const double lock[3] = {20.0, 90.0, 10.0};
        peg_rpy_to_matrix(lock, m);
        peg_matrix_to_rpy(m, back);
        peg_rpy_to_matrix(back, m2);
        for (i = 0; i < 9; i++) CHECK(fabs(m[i] - m2[i]) < 1e-9);
    }
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s GOLDEN_PACKETS_FILE\n", argv[0]);
        return 2;
    }
    memset(&SENSORS, 0, sizeof SENSORS);
    SENSORS.pose[2] = 1.0;
    test_crc_and_sha();
    test_golden(argv[1]);
    test_decode_errors();
    test_sequence_numbers();
    test_episode_and_session_owner();
    test_watchdog_timing();
    test_reset_box_and_sequence_wrap();
    test_a_resent_reset_continues_the_same_move();
    test_authentication();
    test_controller_stops();
    test_config_maxima();
    test_units();
    test_configure();
    test_session_rules();
    test_stops_end_force_control();
    test_reset_moves();
    test_norm_clamp_and_zero_target();
    test_robot_status();
    test_force_scale();
    test_orientation_helpers();
    printf("%d checks, %d failed\n", peg_checks, peg_failures);
    return peg_failures == 0 ? 0 : 1;
}
