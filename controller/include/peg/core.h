/* The controller's portable core: the state machine of docs/protocol.md with its own
 * safety (watchdog, session owner, sequence rule, authentication, limits, the RESET box),
 * independent of the PC. No I/O, no clock, no allocation: the platform layer (MotoPlus on
 * the YRC1000, Linux + MuJoCo for tests) feeds it datagrams and times and applies what it
 * says to the robot.
 *
 * One datagram: act = peg_core_receive(core, data, len, from, now_ns), then
 *   PEG_DO_NOTHING  dropped (counted);
 *   PEG_DO_REPLY    apply core->reference, peg_core_reply(), send to core->reply_to;
 *   PEG_DO_MOVE     start the move to core->start_pose; when there, peg_core_move_done();
 *                   then reply as above;
 *   PEG_DO_RUN      apply core->reference (the clamped target wrench) for one control
 *                   period, peg_core_period_done() with the sensors, then reply.
 * Between datagrams: peg_core_poll(core, now_ns) runs the watchdog; when it returns 1 the
 * platform applies core->reference (zero) at once. */
#ifndef PEG_CORE_H
#define PEG_CORE_H

#include <stddef.h>
#include <stdint.h>

#include "peg/limits.h"
#include "peg/protocol.h"

typedef struct {
    uint32_t ip;    /* IPv4, host byte order */
    uint16_t port;
} peg_addr;

/* Settings, each within the compile-time maxima of peg/limits.h (peg_config_check). */
typedef struct {
    uint32_t period_us;                 /* control period, µs (10000) */
    uint32_t watchdog_periods;          /* periods without a command while running -> hold (3) */
    uint32_t session_timeout_ms;        /* a linked PC silent this long is forgotten (2000) */
    uint32_t peer_ip;                   /* the only PC address commands are taken from; 0: any */
    double max_force_n;                 /* |Fx|, |Fy|, |Fz| of an applied wrench, N */
    double max_torque_nm;               /* |Mx|, |My|, |Mz|, N m */
    double max_force_rate_n_per_s;      /* change of a force component per second */
    double max_torque_rate_nm_per_s;    /* change of a torque component per second */
    double workspace_xy_mm;             /* the guarded box: |x|, |y| <= this (hole frame) */
    double workspace_z_min_mm, workspace_z_max_mm;
    double max_tilt_deg;                /* |roll|, |pitch| from the start pose while running */
    double max_measured_force_n;        /* norm of the measured force: above it, fault */
    double max_measured_torque_nm;      /* norm of the measured torque: above it, fault */
    uint8_t key[PEG_KEY_MAX];           /* the pre-shared key; key_len 0: no authentication */
    size_t key_len;
} peg_config;

/* What the platform measures at the end of a period. */
typedef struct {
    double pose[6];          /* x, y, z (mm), roll, pitch, yaw (deg) of the tip, hole frame */
    double wrench[6];        /* the wrist sensor, N and N m */
    double penetration_um;   /* a simulation diagnostic; 0 on a robot */
    int fault;               /* the platform's own fault (servo alarm, physics failure) */
} peg_sensors;

typedef enum { PEG_DO_NOTHING = 0, PEG_DO_REPLY, PEG_DO_MOVE, PEG_DO_RUN } peg_action;

typedef struct {
    uint32_t received, replies, foreign, foreign_safe_stop, not_linked, old_seq, start_link,
        start_link_refused, auth_failed, run_refused, reset_refused, refused_estop, limit_hit,
        rate_limited, watchdog_trips, faults, session_timeouts, configure, config_refused;
    uint32_t malformed[PEG_DECODE_REASONS];
    uint32_t modes[PEG_MODE_CONFIGURE + 1];
} peg_counters;

typedef struct {
    peg_config cfg;
    uint8_t state;
    uint8_t estop;                 /* set by the platform: RUN and RESET refused */
    uint8_t linked;
    uint8_t has_last_cmd;
    uint8_t limit_hit;             /* the last RUN was clamped or a RESET target refused */
    peg_addr peer;
    uint32_t session;
    uint32_t last_cmd_seq;
    uint64_t last_cmd_ns;
    uint32_t reply_seq;
    uint64_t steps;                /* periods applied since the last RESET */
    double reference[6];           /* the wrench the robot applies now (zero when holding) */
    double start_pose[6];          /* the last accepted RESET target */
    /* the command being answered */
    peg_command pending;
    peg_addr reply_to;
    uint32_t reply_extra;
    uint8_t reply_detail;
    peg_counters counts;
    uint32_t (*random32)(void *ctx);  /* session numbers */
    void *random_ctx;
} peg_core;

/* The defaults (the Python emulator's) into *c. */
void peg_config_defaults(peg_config *c);
/* NULL when every setting is valid and within the compile-time maxima, else the name of
 * the first bad one ("max_force_n", ...). */
const char *peg_config_check(const peg_config *c);

/* Start the core with a checked config (returns the bad field, as peg_config_check, and
 * leaves the core IDLE with zero limits then). random32 gives session numbers. */
const char *peg_core_init(peg_core *core, const peg_config *cfg, uint32_t (*random32)(void *ctx),
                          void *random_ctx);
peg_action peg_core_receive(peg_core *core, const uint8_t *data, size_t len, peg_addr from, uint64_t now_ns);
/* The watchdog and the session timeout; 1 when the watchdog tripped now (reference zeroed). */
int peg_core_poll(peg_core *core, uint64_t now_ns);
/* The monotonic time (ns) the watchdog trips if no command comes; 0 when it is not armed. */
uint64_t peg_core_watchdog_deadline(const peg_core *core);
void peg_core_move_done(peg_core *core);
/* After a RUN's period: the workspace box, the tilt limit and the measured-force stop. */
void peg_core_period_done(peg_core *core, const peg_sensors *s);
/* The STATE answering the pending command, into out[0..cap); returns its size (212) or 0. */
size_t peg_core_reply(peg_core *core, const peg_sensors *s, uint64_t now_ns, uint8_t *out, size_t cap);
/* The settings a CONFIGURE carries, in order (its wrench slots 0-5, then start-pose slots 0-3). */
#define PEG_CONFIG_FIELDS 10
extern const char *const peg_config_fields[PEG_CONFIG_FIELDS];
/* The 1-based index in peg_config_fields of a setting named by peg_config_check; 0 if none. */
unsigned peg_config_field_index(const char *name);
/* Why a tip pose lies outside the guarded box (a static string), or NULL inside it. */
const char *peg_core_outside_box(const peg_config *c, const double pose[6]);

#endif
