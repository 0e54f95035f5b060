/* The YRC1000 application: the portable core (peg/core.h) on MotoPlus.
 *
 * mpUsrRoot starts one task, peg_task, at the priority of an interpolation-clock task
 * (MP_PRI_IP_CLK_TAKE, as MotoROS2 creates its mpClkAnnounce task). It wakes on every
 * interpolation clock (mpClkAnnounce) and on each:
 *   1. reads the clock: the system tick count (tickGet) times the tick length mpGetRtc()
 *      gives in ms (read once at start and logged). mpGetRtc() is a tick LENGTH, not a time
 *      (MotoROS2, MotoPlus samples: mpTaskDelay(ms / mpGetRtc())), and the interpolation
 *      clock's period need not be one tick, so the ticks are read, not assumed;
 *   2. reads the robot's status (e-stop, servo power, alarm: mpReadIO of the addresses
 *      MotoROS2 reads) into peg_core_robot_status, the pose (feedback pulses -> joint angles
 *      -> tool pose) and the wrist force (mpFcsGetForceData), in the hole frame;
 *   3. answers a RUN once it has acted for PEG_REPLY_TICKS clocks, after the core's checks
 *      (peg_core_period_done, once per control period under force control);
 *   4. follows a RESET's move (a lift to the target's height first when below it, then a
 *      MOVL to the target); when it has arrived, starts impedance control and reports the
 *      pose read back (peg_core_move_done: READY only at the requested pose);
 *   5. runs the watchdog and the session timeout (peg_core_poll);
 *   6. ends impedance control (mpFcsEndImp) and holds position whenever the core says force
 *      control is off (HOLD, WATCHDOG_HOLD, SAFE_STOPPED, FAULT, IDLE), and stops any move
 *      the core no longer wants;
 *   7. unless a RUN is in flight, reads at most PEG_RECEIVE_BUDGET datagrams.
 * Each watchdog hold, fault and safe stop is logged with the tick of the event and of the
 * last accepted command (printf: the controller's console), as is the start.
 *
 * Everything is static: no allocation once the task runs. Settings below are compile-time
 * (docs/controller.md lists them with their units and where they come from). */
#include "motoPlus.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "peg/core.h"
#include "peg/units.h"

/* VxWorks' tick counter (tickLib). MotoROS2 declares it the same way for its elapsed times
 * (tickGet() * mpGetRtc()). */
extern ULONG tickGet(void);

#ifndef PEG_PORT
#define PEG_PORT 10040
#endif
#ifndef PEG_PC_ADDRESS
#define PEG_PC_ADDRESS 0xC0A8FF0Au /* 192.168.255.10: the PC on the robot network */
#endif
#define PEG_REPLY_TICKS 2 /* a RUN is answered after acting this many interpolation clocks */
#define PEG_GROUP 0       /* robot R1 */
#ifndef PEG_TOOL
#define PEG_TOOL 1 /* tool 1: the peg tip (taught) */
#endif
#ifndef PEG_USER_FRAME
#define PEG_USER_FRAME 1 /* user frame 1: the hole frame (taught) */
#endif
/* The frame numbers the pendant offers (tool 0-63, user frame 1-63); outside: force control
 * refused (PEG_FAULT_TOOL_FRAME). */
#define PEG_TOOL_MAX 63
#define PEG_USER_FRAME_MAX 63
/* The hole frame's origin in the robot base frame, µm, with its axes parallel to the base
 * frame's (taught: docs/controller.md, "First power-on"). */
#ifndef PEG_HOLE_ORIGIN_UM
#define PEG_HOLE_ORIGIN_UM {0L, 0L, 0L}
#endif
/* The taught nominal tool orientation (MP_COORD rx, ry, rz, 0.0001 deg): the peg's axis
 * along the hole's. The protocol's roll, pitch, yaw are a rotation from it, about the hole
 * frame's axes. Default: the tool pointing straight down, rx 180 deg (public MotoPlus code
 * moves a downward tool with rx = 180 * 10000, ry = rz = 0). */
#ifndef PEG_NOMINAL_TOOL_RPY
#define PEG_NOMINAL_TOOL_RPY {1800000L, 0L, 0L}
#endif
/* Impedance coefficients for mpFcsStartImp (x, y, z, Rx, Ry, Rz), in the API's integer
 * units. No public source gives those units: these are the simulated wrist's values under
 * the fake library's assumed mapping (0.001 SI: g, mN s/m, mN/m; and 0.001 kg m^2,
 * mN m s/rad, mN m/rad); set them from your robot's force-control manual. */
#ifndef PEG_IMP_M
#define PEG_IMP_M {1000, 1000, 1000, 2, 2, 2}
#endif
#ifndef PEG_IMP_D
#define PEG_IMP_D {63246, 63246, 3333333, 89, 89, 89}
#endif
#ifndef PEG_IMP_K
#define PEG_IMP_K {1000000, 1000000, 0, 1000, 1000, 1000}
#endif
/* Their accepted ranges (inclusive); outside: force control refused
 * (PEG_FAULT_IMPEDANCE_SETTING). A mass and a damping must be positive. */
#define PEG_IMP_M_MIN 1
#define PEG_IMP_M_MAX 100000000
#define PEG_IMP_D_MIN 1
#define PEG_IMP_D_MAX 100000000
#define PEG_IMP_K_MIN 0
#define PEG_IMP_K_MAX 100000000
#ifndef PEG_MOVE_SPEED_TENTH_MM_PER_S
#define PEG_MOVE_SPEED_TENTH_MM_PER_S 100 /* 10 mm/s to a RESET pose (MP_SPEED v) */
#endif
#ifndef PEG_MOVE_SPEED_TENTH_DEG_PER_S
#define PEG_MOVE_SPEED_TENTH_DEG_PER_S 100 /* 10 deg/s (MP_SPEED vr) */
#endif
/* The D variable that keeps the boot counter across power cycles (mpGetVarData /
 * mpPutVarData); it must be reserved for this application. */
#ifndef PEG_BOOT_VAR_INDEX
#define PEG_BOOT_VAR_INDEX 90
#endif
/* The user alarm raised for a setting that refuses force control (mpSetAlarm takes 8000-8999). */
#ifndef PEG_ALARM_CODE
#define PEG_ALARM_CODE 8050
#endif
/* The force-control API's scale, counts per N and per N m, has no default: it is measured on
 * the robot (docs/controller.md, "Force units"). Unset, force control is refused. */
#if defined(PEG_COMMISSIONING) && (!defined(PEG_FCS_COUNTS_PER_N) || !defined(PEG_FCS_COUNTS_PER_NM))
#error "PEG_COMMISSIONING needs a provisional PEG_FCS_COUNTS_PER_N and PEG_FCS_COUNTS_PER_NM"
#endif
/* The robot's status inputs (MotoROS2 reads these): e-stop (external, pendant, controller;
 * 0 while pressed), servo on, energy-saving mode, alarms (major, minor, system, user). */
#define PEG_IO_COUNT 8
static const ULONG PEG_STATUS_IO[PEG_IO_COUNT] = {80025uL, 80026uL, 80027uL, 50073uL,
                                                  50727uL, 50010uL, 50011uL, 50012uL};
#define PEG_IO_ALARM_USER 50013uL

static peg_core core;
static peg_sensors sensors;
static uint8_t rx[2048];
static uint8_t tx[PEG_STATE_SIZE];
static int sock = -1;
static int run_pending = 0;
static unsigned run_ticks = 0;
static int tick_ms = 0;            /* mpGetRtc(): the length of one system tick, ms */
static ULONG last_tick = 0;        /* tickGet() at the last clock */
static uint64_t ticks = 0;         /* system ticks since start (rollover-free) */
static uint64_t clocks = 0;        /* interpolation clocks since start */
static int impedance_on = 0;
static uint64_t last_period_ns = 0; /* the last peg_core_period_done */
static unsigned end_imp_calls = 0; /* mpFcsEndImp calls (the log's) */
static int move_leg = 0;           /* 0: no move; 1: the lift; 2: to the target */
static MP_COORD move_target;       /* the final leg's target (base frame, tool) */
static peg_fault setting_fault = PEG_FAULT_NONE; /* a setting that refuses force control */
static uint32_t boot_counter = 0;  /* this boot's number (the D variable) */
static uint32_t link_counter = 0;  /* START_LINKs this boot */
static uint8_t last_state = PEG_IDLE;

/* A console line (MotoPlus programs print with printf), flushed at once. */
static void log_line(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    (void)vprintf(fmt, ap);
    va_end(ap);
    (void)fflush(stdout);
}

static uint64_t now_ns(void)
{
    return ticks * (uint64_t)tick_ms * 1000000ull;
}

/* The tick of a time from now_ns(). */
static unsigned long tick_of(uint64_t ns)
{
    return (unsigned long)(ns / ((uint64_t)tick_ms * 1000000ull));
}

static void read_clock(void)
{
    ULONG t = tickGet();
    ticks += (ULONG)(t - last_tick); /* unsigned: a rollover of the counter is one more tick */
    last_tick = t;
    clocks++;
}

/* The boot counter: D[PEG_BOOT_VAR_INDEX] read, incremented and written back. */
static int next_boot(void)
{
    MP_VAR_INFO info;
    MP_VAR_DATA data;
    LONG value = 0;
    memset(&info, 0, sizeof info);
    memset(&data, 0, sizeof data);
    info.usType = MP_RESTYPE_VAR_D;
    info.usIndex = PEG_BOOT_VAR_INDEX;
    if (mpGetVarData(&info, &value, 1) != 0) {
        return -1;
    }
    boot_counter = (uint32_t)value + 1u;
    data.usType = MP_RESTYPE_VAR_D;
    data.usIndex = PEG_BOOT_VAR_INDEX;
    data.ulValue = (LONG)boot_counter;
    return mpPutVarData(&data, 1) == 0 ? 0 : -1;
}

/* Session numbers: the boot counter (kept in a D variable across power cycles) in the high
 * 16 bits and this boot's link counter in the low 16, so no two links share one across
 * reboots (65 536 boots of 65 535 links; past that many links a boot takes a new boot
 * number). Not a nonce from the PC: a replayed START_LINK replays its nonce too, and the
 * session (the tags' replay protection) would repeat with it. The tags' secrecy is the
 * key's, not this number's. */
static uint32_t session_number(void *ctx)
{
    (void)ctx;
    if (++link_counter > 0xFFFFu) {
        if (next_boot() != 0) {
            log_line("peg: tick %lu: the boot counter D%03d cannot be written\n", (unsigned long)ticks,
                   PEG_BOOT_VAR_INDEX);
        }
        link_counter = 1u;
    }
    return ((boot_counter & 0xFFFFu) << 16) | link_counter;
}

static void raise_alarm(const char *msg, int sub)
{
    char text[32]; /* MotoROS2 keeps alarm messages within 32 bytes */
    (void)snprintf(text, sizeof text, "%s", msg);
    (void)mpSetAlarm(PEG_ALARM_CODE, text, (UCHAR)sub);
    log_line("peg: tick %lu: alarm %d: %s\n", (unsigned long)ticks, PEG_ALARM_CODE, text);
}

/* The reference force, only while impedance control is on; a failure is a fault. */
static void apply_reference(void)
{
    MP_FCS_AXES_DATA fref;
    int i, bad = 0;
    if (!impedance_on) {
        return;
    }
    for (i = 0; i < 6; i++) {
        fref[i] = (int)peg_to_counts(core.reference[i], i < 3 ? core.cfg.counts_per_n : core.cfg.counts_per_nm, &bad);
    }
    if (bad) { /* cannot happen within the limits; never send a saturated force */
        memset(fref, 0, sizeof fref);
    }
    if (mpFcsSetReferenceForce(MP_FCS_R1ID, fref) != E_FCS_SUCCESS) {
        peg_core_fault(&core, PEG_FAULT_REFERENCE);
    }
}

/* Impedance control off and the position held where the arm is (no move queued). */
static void end_impedance(void)
{
    if (!impedance_on) {
        return;
    }
    {
        MP_FCS_AXES_DATA zero;
        memset(zero, 0, sizeof zero);
        (void)mpFcsSetReferenceForce(MP_FCS_R1ID, zero);
    }
    (void)mpFcsEndImp(MP_FCS_R1ID);
    impedance_on = 0;
    end_imp_calls++;
    log_line("peg: tick %lu: impedance off (mpFcsEndImp %u), position held\n", (unsigned long)ticks, end_imp_calls);
}

static void stop_move(void)
{
    if (move_leg == 0) {
        return;
    }
    (void)mpMotStop(0);
    (void)mpMotTargetClear(1u << PEG_GROUP, 0);
    move_leg = 0;
}

static int read_pose(MP_COORD *c)
{
    MP_CTRL_GRP_SEND_DATA grp;
    MP_FB_PULSE_POS_RSP_DATA fb;
    long pulse[MP_GRP_AXES_NUM], angle[MP_GRP_AXES_NUM];
    BITSTRING fig = 0;
    memset(&grp, 0, sizeof grp);
    grp.sCtrlGrp = PEG_GROUP;
    return (mpGetFBPulsePos(&grp, &fb) != 0 || mpConvFBPulseToPulse(PEG_GROUP, fb.lPos, pulse) != 0 ||
            mpConvPulseToAngle(PEG_GROUP, pulse, angle) != 0 ||
            mpConvAxesToCartPos(PEG_GROUP, angle, PEG_TOOL, &fig, c) != 0)
               ? -1
               : 0;
}

static int sense(peg_sensors *s)
{
    static const long origin[3] = PEG_HOLE_ORIGIN_UM;
    static const long nominal[3] = PEG_NOMINAL_TOOL_RPY;
    MP_COORD c;
    MP_FCS_AXES_DATA f;
    double tool[3], nom[3];
    int i;
    memset(s, 0, sizeof *s);
    if (read_pose(&c) != 0 || mpFcsGetForceData(MP_FCS_R1ID, FCS_USER_TYPE, PEG_USER_FRAME, f) != E_FCS_SUCCESS) {
        s->fault = 1;
        return -1;
    }
    s->pose[0] = peg_from_counts((int32_t)(c.x - origin[0]), PEG_UM_PER_MM);
    s->pose[1] = peg_from_counts((int32_t)(c.y - origin[1]), PEG_UM_PER_MM);
    s->pose[2] = peg_from_counts((int32_t)(c.z - origin[2]), PEG_UM_PER_MM);
    tool[0] = peg_from_counts((int32_t)c.rx, PEG_TENTH_MDEG_PER_DEG);
    tool[1] = peg_from_counts((int32_t)c.ry, PEG_TENTH_MDEG_PER_DEG);
    tool[2] = peg_from_counts((int32_t)c.rz, PEG_TENTH_MDEG_PER_DEG);
    for (i = 0; i < 3; i++) {
        nom[i] = peg_from_counts((int32_t)nominal[i], PEG_TENTH_MDEG_PER_DEG);
    }
    peg_relative_from_tool(tool, nom, s->pose + 3);
    for (i = 0; i < 6; i++) {
        double scale = i < 3 ? core.cfg.counts_per_n : core.cfg.counts_per_nm;
        /* no scale: no measurement (the core flags it), never a guessed number */
        s->wrench[i] = scale > 0.0 ? peg_from_counts(f[i], scale) : (double)NAN;
    }
    return 0;
}

static void reply(void)
{
    struct sockaddr_in to;
    if (peg_core_reply(&core, &sensors, now_ns(), tx, sizeof tx) != PEG_STATE_SIZE) {
        return;
    }
    memset(&to, 0, sizeof to);
    to.sin_family = AF_INET;
    to.sin_port = mpHtons(core.reply_to.port);
    to.sin_addr.s_addr = mpHtonl(core.reply_to.ip);
    (void)mpSendTo(sock, (const char *)tx, (int)sizeof tx, 0, (struct sockaddr *)&to, (int)sizeof to);
}

static int send_target(const MP_COORD *dst, int id)
{
    MP_TARGET target;
    MP_SPEED speed;
    memset(&target, 0, sizeof target);
    memset(&speed, 0, sizeof speed);
    target.id = id;
    target.intp = MP_MOVL_TYPE;
    target.dst.coord = *dst;
    speed.v = PEG_MOVE_SPEED_TENTH_MM_PER_S;
    speed.vr = PEG_MOVE_SPEED_TENTH_DEG_PER_S;
    if (mpMotSetCoord(PEG_GROUP, MP_BASE_TYPE, 0) != 0 || mpMotSetTool(PEG_GROUP, PEG_TOOL) != 0 ||
        mpMotSetSpeed(PEG_GROUP, &speed) != 0 || mpMotTargetSend(1u << PEG_GROUP, &target, NO_WAIT) != 0 ||
        mpMotStart(0) != 0) {
        return -1;
    }
    return 0;
}

/* A RESET to a new target: whatever move is under way is dropped (stop, clear), impedance
 * control is off (the core's MOVING), then the move starts: from below the target's height,
 * straight up to it first (never dragged sideways out of the hole), then to the target. */
static void start_move(void)
{
    static const long origin[3] = PEG_HOLE_ORIGIN_UM;
    static const long nominal[3] = PEG_NOMINAL_TOOL_RPY;
    double nom[3], tool[3];
    MP_COORD now, lift;
    int i, bad = 0;
    end_impedance();
    if (move_leg != 0) {
        (void)mpMotStop(0);
        (void)mpMotTargetClear(1u << PEG_GROUP, 0);
        move_leg = 0;
    }
    if (setting_fault != PEG_FAULT_NONE) { /* refused at start: never under force control */
        peg_core_fault(&core, setting_fault);
        return;
    }
    for (i = 0; i < 3; i++) {
        nom[i] = peg_from_counts((int32_t)nominal[i], PEG_TENTH_MDEG_PER_DEG);
    }
    peg_tool_from_relative(core.start_pose + 3, nom, tool);
    memset(&move_target, 0, sizeof move_target);
    move_target.x = origin[0] + peg_to_counts(core.start_pose[0], PEG_UM_PER_MM, &bad);
    move_target.y = origin[1] + peg_to_counts(core.start_pose[1], PEG_UM_PER_MM, &bad);
    move_target.z = origin[2] + peg_to_counts(core.start_pose[2], PEG_UM_PER_MM, &bad);
    move_target.rx = peg_to_counts(tool[0], PEG_TENTH_MDEG_PER_DEG, &bad);
    move_target.ry = peg_to_counts(tool[1], PEG_TENTH_MDEG_PER_DEG, &bad);
    move_target.rz = peg_to_counts(tool[2], PEG_TENTH_MDEG_PER_DEG, &bad);
    if (bad || read_pose(&now) != 0) { /* the core checked the box; a saturated target is never sent */
        peg_core_fault(&core, PEG_FAULT_MOVE);
        return;
    }
    if (now.z < move_target.z) {
        lift = now;
        lift.z = move_target.z;
        if (send_target(&lift, 1) != 0) {
            peg_core_fault(&core, PEG_FAULT_MOVE);
            return;
        }
        move_leg = 1;
    } else {
        if (send_target(&move_target, 2) != 0) {
            peg_core_fault(&core, PEG_FAULT_MOVE);
            return;
        }
        move_leg = 2;
    }
}

static void follow_move(void)
{
    static MP_FCS_AXES_DATA m = PEG_IMP_M, d = PEG_IMP_D, k = PEG_IMP_K;
    int got = 0;
    if (move_leg == 0 || core.state != PEG_MOVING) {
        return;
    }
    if (mpMotTargetReceive(PEG_GROUP, move_leg, &got, NO_WAIT, 0) != 0 || got != move_leg) {
        return; /* still on its way */
    }
    if (move_leg == 1) {
        if (send_target(&move_target, 2) != 0) {
            move_leg = 0;
            peg_core_fault(&core, PEG_FAULT_MOVE);
            return;
        }
        move_leg = 2;
        return;
    }
    move_leg = 0;
    /* impedance control centred where the move ended, target forces in the hole frame */
    if (mpFcsStartImp(MP_FCS_R1ID, m, d, k, FCS_USER_TYPE, PEG_USER_FRAME, FCS_CART_AXES_MASK, 0) != E_FCS_SUCCESS) {
        peg_core_fault(&core, PEG_FAULT_IMPEDANCE);
        return;
    }
    impedance_on = 1;
    last_period_ns = now_ns();
    log_line("peg: tick %lu: impedance on (mpFcsStartImp)\n", (unsigned long)ticks);
    if (sense(&sensors) != 0) {
        peg_core_fault(&core, PEG_FAULT_SENSOR);
        return;
    }
    peg_core_move_done(&core, sensors.pose); /* READY only when the pose read back is the target */
}

/* Impedance control and motion as the core's state wants them. */
static void follow_core(void)
{
    if (!peg_core_force_control(&core)) {
        end_impedance();
    }
    if (core.state != PEG_MOVING) {
        stop_move();
    }
}

/* Log a state the controller entered on its own or on a stop. */
static void log_state(void)
{
    const char *what = NULL;
    if (core.state == last_state) {
        return;
    }
    if (core.state == PEG_WATCHDOG_HOLD) {
        what = "watchdog hold";
    } else if (core.state == PEG_SAFE_STOPPED) {
        what = "safe stop";
    } else if (core.state == PEG_FAULT) {
        what = "fault";
    }
    if (what != NULL) {
        log_line("peg: tick %lu: %s%s%s (last command at tick %lu)\n", (unsigned long)ticks, what,
               core.state == PEG_FAULT ? " " : "", core.state == PEG_FAULT ? peg_fault_name(core.fault) : "",
               core.has_last_cmd ? tick_of(core.last_cmd_ns) : 0ul);
    }
    last_state = core.state;
}

/* One tick's watchdog and session timeout. The reference set now stays until the next
 * clock, so the core is asked about the time of the next tick: the hold is in force by the
 * watchdog's deadline, never after it. */
static void poll_core(void)
{
    if (peg_core_poll(&core, now_ns() + (uint64_t)tick_ms * 1000000ull)) {
        apply_reference();
    }
}

static void read_status(void)
{
    MP_IO_INFO io[PEG_IO_COUNT + 1];
    USHORT v[PEG_IO_COUNT + 1];
    int i, estop, servo, alarm;
    for (i = 0; i < PEG_IO_COUNT; i++) {
        io[i].ulAddr = PEG_STATUS_IO[i];
    }
    io[PEG_IO_COUNT].ulAddr = PEG_IO_ALARM_USER;
    if (mpReadIO(io, v, PEG_IO_COUNT + 1) != 0) {
        peg_core_robot_status(&core, 1, 0, 1); /* unknown status: treated as stopped */
        return;
    }
    estop = v[0] == 0 || v[1] == 0 || v[2] == 0;
    servo = v[3] != 0 && v[4] == 0;
    alarm = v[5] != 0 || v[6] != 0 || v[7] != 0 || v[8] != 0;
    peg_core_robot_status(&core, estop, servo, alarm);
}

static void read_commands(void)
{
    unsigned n_read;
    for (n_read = 0; n_read < PEG_RECEIVE_BUDGET; n_read++) {
        fd_set readable;
        struct timeval no_wait = {0, 0};
        struct sockaddr_in from;
        int from_len = (int)sizeof from, n;
        peg_addr src;
        peg_action act;
        FD_ZERO(&readable);
        FD_SET(sock, &readable);
        if (mpSelect(sock + 1, &readable, NULL, NULL, &no_wait) <= 0) {
            return;
        }
        n = mpRecvFrom(sock, (char *)rx, (int)sizeof rx, 0, (struct sockaddr *)&from, &from_len);
        if (n <= 0) {
            return;
        }
        src.ip = mpNtohl(from.sin_addr.s_addr);
        src.port = mpNtohs(from.sin_port);
        act = peg_core_receive(&core, rx, (size_t)n, src, now_ns());
        if (act == PEG_DO_MOVE) {
            start_move(); /* a new target: the old move dropped, this one started */
        }
        follow_core();
        log_state();
        if (act == PEG_DO_MOVE) {
            reply(); /* MOVING until it arrives; the PC resends RESET */
        } else if (act == PEG_DO_RUN) {
            apply_reference();
            run_pending = 1; /* answered once it has acted for PEG_REPLY_TICKS clocks */
            run_ticks = 0;
            return;
        } else if (act == PEG_DO_REPLY) {
            apply_reference();
            reply();
        }
    }
}

/* Settings that refuse force control, checked once at start. */
static peg_fault check_settings(void)
{
    static const int m[6] = PEG_IMP_M, d[6] = PEG_IMP_D, k[6] = PEG_IMP_K;
    int i;
    if (PEG_TOOL < 0 || PEG_TOOL > PEG_TOOL_MAX || PEG_USER_FRAME < 1 || PEG_USER_FRAME > PEG_USER_FRAME_MAX) {
        return PEG_FAULT_TOOL_FRAME;
    }
    for (i = 0; i < 6; i++) {
        if (m[i] < PEG_IMP_M_MIN || m[i] > PEG_IMP_M_MAX || d[i] < PEG_IMP_D_MIN || d[i] > PEG_IMP_D_MAX ||
            k[i] < PEG_IMP_K_MIN || k[i] > PEG_IMP_K_MAX) {
            return PEG_FAULT_IMPEDANCE_SETTING;
        }
    }
    return PEG_FAULT_NONE;
}

static int peg_task(int a1, int a2, int a3, int a4, int a5, int a6, int a7, int a8, int a9, int a10)
{
    peg_config cfg;
    struct sockaddr_in addr;
    MP_FCS_AXES_DATA offset;
    (void)a1; (void)a2; (void)a3; (void)a4; (void)a5; (void)a6; (void)a7; (void)a8; (void)a9; (void)a10;
    sock = mpSocket(AF_INET, SOCK_DGRAM, 0);
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = mpHtons(PEG_PORT);
    addr.sin_addr.s_addr = mpHtonl(INADDR_ANY);
    if (sock < 0 || mpBind(sock, (struct sockaddr *)&addr, (int)sizeof addr) < 0) {
        raise_alarm("PEG SOCKET FAILED", 4);
        return -1;
    }
    tick_ms = mpGetRtc();
    last_tick = tickGet();
    log_line("peg: start: mpGetRtc() = %d ms per tick, tick count %lu (the ticks below count from here)\n", tick_ms, (unsigned long)last_tick);
    if (tick_ms <= 0) {
        raise_alarm("PEG TICK LENGTH NOT POSITIVE", 1);
        return -1;
    }
    if (next_boot() != 0) {
        log_line("peg: start: the boot counter D%03d cannot be read or written: not started\n", PEG_BOOT_VAR_INDEX);
        raise_alarm("PEG BOOT COUNTER D VAR FAILED", 2);
        return -1;
    }
    log_line("peg: start: boot %lu (D%03d), sessions 0x%04lx0001 on\n", (unsigned long)boot_counter,
           PEG_BOOT_VAR_INDEX, (unsigned long)(boot_counter & 0xFFFFu));
    peg_config_defaults(&cfg);
    cfg.peer_ip = PEG_PC_ADDRESS;
#ifdef PEG_FCS_COUNTS_PER_N
    cfg.counts_per_n = PEG_FCS_COUNTS_PER_N;
#endif
#ifdef PEG_FCS_COUNTS_PER_NM
    cfg.counts_per_nm = PEG_FCS_COUNTS_PER_NM;
#endif
#ifdef PEG_COMMISSIONING
    cfg.commissioning = 1;
#endif
    if (peg_core_init(&core, &cfg, session_number, NULL) != NULL) {
        raise_alarm("PEG SETTING OUT OF RANGE", 3);
        return -1; /* a compile-time setting outside the maxima: never run */
    }
    setting_fault = check_settings();
    if (setting_fault == PEG_FAULT_NONE && !cfg.commissioning && (cfg.counts_per_n == 0.0 || cfg.counts_per_nm == 0.0)) {
        setting_fault = PEG_FAULT_FORCE_SCALE;
    }
    if (setting_fault != PEG_FAULT_NONE) { /* latched: every reply says why (FAULT, detail) */
        peg_core_fault(&core, setting_fault);
        log_line("peg: start: force control refused: %s\n", peg_fault_name(setting_fault));
        raise_alarm(setting_fault == PEG_FAULT_FORCE_SCALE       ? "PEG FORCE SCALE NOT SET"
                    : setting_fault == PEG_FAULT_TOOL_FRAME      ? "PEG TOOL/USER FRAME NO. RANGE"
                                                                 : "PEG IMPEDANCE COEFF RANGE",
                    (int)setting_fault);
        last_state = core.state;
    }
    if (cfg.commissioning) {
        log_line("peg: start: commissioning: force capped at %g N, %g N m\n", PEG_COMMISSIONING_MAX_FORCE_N,
               PEG_COMMISSIONING_MAX_TORQUE_NM);
    }
    memset(offset, 0, sizeof offset);
    (void)mpFcsStartMeasuring(MP_FCS_R1ID, 100, offset);
    for (;;) {
        if (mpClkAnnounce(MP_INTERPOLATION_CLK) != 0) {
            raise_alarm("PEG mpClkAnnounce FAILED", 5);
            peg_core_fault(&core, PEG_FAULT_PLATFORM);
            follow_core();
            return -1;
        }
        read_clock();
        read_status();
        (void)sense(&sensors);
        /* the core's checks (workspace, tilt, measured force, the force scale) once per
         * control period under force control: the first clock a period after the last. Its
         * settle test divides the tip's travel by the period, so a call every clock would
         * read a speed too low by period / tick. */
        if (peg_core_force_control(&core) && now_ns() - last_period_ns >= (uint64_t)core.cfg.period_us * 1000u) {
            peg_core_period_done(&core, &sensors);
            last_period_ns = now_ns();
        }
        follow_core();
        if (run_pending && ++run_ticks >= PEG_REPLY_TICKS) {
            apply_reference(); /* zero after the core's own stop */
            reply();
            run_pending = 0;
        }
        follow_move();
        poll_core();
        follow_core();
        log_state();
        if (!run_pending) {
            read_commands();
        }
    }
}

#ifdef PEG_MOTOPLUS_DIAGNOSTICS
/* The core, for a test build's counters (never on the controller). */
const peg_core *peg_motoplus_core(void);
const peg_core *peg_motoplus_core(void)
{
    return &core;
}
#endif

void mpUsrRoot(int a1, int a2, int a3, int a4, int a5, int a6, int a7, int a8, int a9, int a10)
{
    /* the interpolation-clock priority, as MotoROS2's mpClkAnnounce task (only one such task
     * may exist on a controller: this application and MotoROS2 exclude each other) */
    if (mpCreateTask(MP_PRI_IP_CLK_TAKE, MP_STACK_SIZE, peg_task, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10) == ERROR) {
        raise_alarm("PEG FAILED TO CREATE TASK", 0);
    }
    mpExitUsrRoot;
}
