/* The controller's portable core: the state machine of docs/protocol.md with its own
 * safety (watchdog, session owner, sequence rule, authentication, limits, the RESET box),
 * independent of the PC. No I/O, no clock, no allocation: the platform layer (MotoPlus on
 * the YRC1000, Linux + MuJoCo for tests) feeds it datagrams and times and applies what it
 * says to the robot.
 *
 * One datagram: act = peg_core_receive(core, data, len, from, now_ns), then
 *   PEG_DO_NOTHING  dropped (counted);
 *   PEG_DO_REPLY    apply core->reference, peg_core_reply(), send to core->reply_to;
 *   PEG_DO_MOVE     (re)start the move to core->start_pose, dropping any move under way;
 *                   when it ends, peg_core_move_done() with the pose reached (READY only
 *                   there); then reply as above;
 *   PEG_DO_RUN      apply core->reference (the clamped target wrench) for one control
 *                   period, peg_core_period_done() with the sensors, then reply.
 * Force control: peg_core_force_control() says whether impedance control must be on (READY,
 * RUNNING). When it turns 0 the platform ends impedance control and holds position; it
 * starts it only when a move has ended, before peg_core_move_done(). A platform failure
 * (a force reference not set, impedance not started) goes in with peg_core_fault().
 * Between datagrams: peg_core_poll(core, now_ns) runs the watchdog and the session timeout;
 * when it returns 1 the platform applies core->reference (zero) at once. The robot's own
 * status (e-stop, servo power, alarm) goes in with peg_core_robot_status() every tick. */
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
    /* The force-control API's scale, counts per N and per N m (mpFcsSetReferenceForce and
     * mpFcsGetForceData). 0: not set, and force control is refused (PEG_FAULT_FORCE_SCALE)
     * unless commissioning. No default: it is the robot's, measured (docs/controller.md). */
    double counts_per_n, counts_per_nm;
    uint8_t commissioning;              /* the scale is provisional: force capped (limits.h) */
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

/* Why the controller is in FAULT (the STATE's detail while FAULT), named by peg_fault_name. */
typedef enum {
    PEG_FAULT_NONE = 0,
    PEG_FAULT_WORKSPACE,         /* the tip left the guarded box */
    PEG_FAULT_TILT,              /* roll or pitch beyond max_tilt_deg from the start pose */
    PEG_FAULT_MEASURED_FORCE,    /* measured force norm above max_measured_force_n */
    PEG_FAULT_MEASURED_TORQUE,   /* measured torque norm above max_measured_torque_nm */
    PEG_FAULT_SENSOR,            /* a failed or non-finite measurement */
    PEG_FAULT_PLATFORM,          /* the platform's own (a physics failure in a simulation) */
    PEG_FAULT_REFERENCE,         /* the force reference could not be set */
    PEG_FAULT_IMPEDANCE,         /* impedance control did not start */
    PEG_FAULT_FORCE_SCALE,       /* counts_per_n / counts_per_nm not set: force control refused */
    PEG_FAULT_IMPEDANCE_SETTING, /* an impedance coefficient outside its range */
    PEG_FAULT_TOOL_FRAME,        /* the tool or user frame number outside its range */
    PEG_FAULT_FORCE_DISAGREES,   /* settled, the measured Fz does not balance the reference */
    PEG_FAULT_OFF_TARGET,        /* the move ended away from the RESET target */
    PEG_FAULT_SERVO_OFF,         /* servo power went off with force control on or moving */
    PEG_FAULT_ALARM,             /* the robot controller raised an alarm */
    PEG_FAULT_MOVE,              /* the move could not be started */
    PEG_FAULTS
} peg_fault;

typedef struct {
    uint32_t received, replies, foreign, foreign_safe_stop, not_linked, old_seq, start_link,
        start_link_refused, auth_failed, run_refused, reset_refused, refused_estop, limit_hit,
        rate_limited, watchdog_trips, faults, session_timeouts, configure, config_refused, stops_unlinked,
        stops_untracked;
    uint32_t malformed[PEG_DECODE_REASONS];
    uint32_t modes[PEG_MODE_CONFIGURE + 1];
} peg_counters;

typedef struct {
    peg_config cfg;
    uint8_t state;
    uint8_t estop;                 /* peg_core_robot_status: RUN and RESET refused */
    uint8_t servo_off, alarm;      /* peg_core_robot_status */
    uint8_t fault;                 /* peg_fault: why FAULT (the reply's detail) */
    uint8_t sensor_fault;          /* the last reply's measurement failed */
    uint32_t settled_periods;      /* RUN periods in a row with the tip settled (the scale check) */
    double last_z_mm;              /* the tip's z at the last period_done */
    double agree_ref;              /* the reference Fz the settled periods were counted under */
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
/* The move of the last RESET ended at pose (mm, deg): READY when within PEG_AT_START_MM /
 * _DEG of the target, else FAULT (PEG_FAULT_OFF_TARGET). Ignored unless MOVING. */
void peg_core_move_done(peg_core *core, const double pose[6]);
/* Whether impedance control must be on now (READY, RUNNING): 0 means off, position held. */
int peg_core_force_control(const peg_core *core);
/* A platform failure: zero reference, FAULT latched with the reason (until RESET). */
void peg_core_fault(peg_core *core, peg_fault why);
/* The robot's status, every tick: an e-stop holds and latches SAFE_STOPPED; servo power off or
 * an alarm while moving or under force control holds and latches FAULT. All are reported in
 * every reply, and RUN and RESET are refused while any is set. */
void peg_core_robot_status(peg_core *core, int estop, int servo_on, int alarm);
/* After each period under force control (READY, RUNNING): the workspace box, the tilt limit,
 * the measured-force stop and, running, the force-scale check. */
void peg_core_period_done(peg_core *core, const peg_sensors *s);
/* The name of a fault ("workspace", "tilt", ..., "force_scale", ...); "?" when unknown. */
const char *peg_fault_name(unsigned fault);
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
