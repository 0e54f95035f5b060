/* The YRC1000 UDP protocol, version 1 (docs/protocol.md): fixed-size little-endian packets,
 * a 24-byte header, a CRC32 last; commands optionally carry a truncated HMAC-SHA256.
 *
 * Portable C99: no MotoPlus or POSIX call; byte order and layout are written out byte by
 * byte, so the code is the same on any host. Doubles are IEEE 754 binary64. */
#ifndef PEG_PROTOCOL_H
#define PEG_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define PEG_VERSION 1u
#define PEG_HEADER_SIZE 24u
#define PEG_COMMAND_SIZE 132u
#define PEG_COMMAND_AUTH_SIZE 148u
#define PEG_STATE_SIZE 212u
#define PEG_MIN_PACKET 28u     /* header + CRC */
#define PEG_SIGNED_SIZE 128u   /* bytes of a command the tag covers */
#define PEG_TAG_SIZE 16u       /* HMAC-SHA256, first 16 bytes */
#define PEG_KEY_MIN 16u
#define PEG_KEY_MAX 64u
#define PEG_MAX_SEQ 0xFFFFFFFFu
#define PEG_FLAG_AUTH 1u
/* Datagrams a receive loop reads before it checks its watchdog again. */
#define PEG_RECEIVE_BUDGET 32u

enum peg_packet_type { PEG_TYPE_COMMAND = 1, PEG_TYPE_STATE = 2 };

enum peg_mode {
    PEG_MODE_START_LINK = 1,
    PEG_MODE_RESET = 2,
    PEG_MODE_RUN = 3,
    PEG_MODE_HOLD = 4,
    PEG_MODE_SAFE_STOP = 5,
    PEG_MODE_STOP_LINK = 6,
    PEG_MODE_CONFIGURE = 7
};

enum peg_controller_state {
    PEG_IDLE = 0,
    PEG_HOLDING = 1,
    PEG_MOVING = 2,
    PEG_READY = 3,
    PEG_RUNNING = 4,
    PEG_WATCHDOG_HOLD = 5,
    PEG_SAFE_STOPPED = 6,
    PEG_FAULT = 7
};

enum peg_status_flag {
    PEG_STATUS_LIMIT_HIT = 1u,
    PEG_STATUS_ESTOP = 2u,
    PEG_STATUS_FAULT = 4u,
    PEG_STATUS_WATCHDOG = 8u,
    PEG_STATUS_AT_START = 16u,
    PEG_STATUS_SAFE_STOPPED = 32u,
    PEG_STATUS_REFUSED = 64u,
    PEG_STATUS_AUTH_REQUIRED = 128u,
    PEG_STATUS_AUTH_FAILED = 256u,
    PEG_STATUS_CONFIG_REFUSED = 512u,
    PEG_STATUS_SENSOR_FAULT = 1024u,  /* this reply's pose and wrench are not measurements (zeros) */
    PEG_STATUS_SERVO_OFF = 2048u,     /* the robot's servo power is off */
    PEG_STATUS_ALARM = 4096u,         /* the robot controller has an alarm */
    PEG_STATUS_COMMISSIONING = 8192u  /* a provisional force scale: force capped (docs/controller.md) */
};
#define PEG_STATUS_ALL 0x3FFFu

/* Why a datagram was dropped: the reasons of peg_torchrl.robot.protocol.REASONS, in order. */
typedef enum {
    PEG_DECODE_OK = 0,
    PEG_ERR_SHORT,
    PEG_ERR_MAGIC,
    PEG_ERR_VERSION,
    PEG_ERR_TYPE,
    PEG_ERR_LENGTH,
    PEG_ERR_CRC,
    PEG_ERR_VALUE,
    PEG_DECODE_REASONS
} peg_decode_result;

/* PC -> controller. wrench: Fx, Fy, Fz (N), Mx, My, Mz (N m); start_pose: x, y, z (mm),
 * roll, pitch, yaw (deg) of the peg tip in the hole frame. */
typedef struct {
    uint32_t seq;
    uint64_t t_send_ns;
    uint8_t mode;
    uint8_t tagged;  /* 148 bytes with an authentication tag (checked by peg_tag_valid) */
    double wrench[6];
    double start_pose[6];
} peg_command;

/* Controller -> PC: the state after the command echo_seq was applied. */
typedef struct {
    uint32_t seq;
    uint32_t echo_seq;
    uint64_t t_send_ns;
    uint64_t t_echo_ns;
    uint8_t state;
    uint8_t detail;  /* with CONFIG_REFUSED: the 1-based index of the refused setting; in FAULT:
                      * why (peg_fault of peg/core.h) */
    uint32_t status;
    uint32_t period_us;
    uint32_t session;
    uint64_t time_ns;
    double pose[6];
    double wrench[6];
    double applied_wrench[6];
    double penetration_um;
} peg_state;

/* The name of a decode result ("ok", "short", "magic", ..., "value"). */
const char *peg_decode_reason(peg_decode_result r);

/* Check and decode one datagram; only the listed results are returned, nothing is read
 * beyond data[len - 1] and *out is written only on PEG_DECODE_OK. */
peg_decode_result peg_decode_command(const uint8_t *data, size_t len, peg_command *out);
peg_decode_result peg_decode_state(const uint8_t *data, size_t len, peg_state *out);

/* Encode into out[0..cap); return the size written (132, or 148 with a key), 0 when cap is
 * too small or the key's length is outside PEG_KEY_MIN..PEG_KEY_MAX. */
size_t peg_encode_command(const peg_command *cmd, const uint8_t *key, size_t key_len, uint32_t session,
                          uint8_t *out, size_t cap);
size_t peg_encode_state(const peg_state *st, uint8_t *out, size_t cap);

/* Whether the authenticated command data[0..len) carries the right tag for session under
 * key (compared in constant time). */
int peg_tag_valid(const uint8_t *key, size_t key_len, uint32_t session, const uint8_t *data, size_t len);

/* Serial-number arithmetic on u32 (RFC 1982): seq comes after last. */
int peg_seq_newer(uint32_t seq, uint32_t last);
/* The sequence number after seq: 1, 2, ..., 2^32 - 1, then 1 (0 is never sent). */
uint32_t peg_next_seq(uint32_t seq);

#endif
