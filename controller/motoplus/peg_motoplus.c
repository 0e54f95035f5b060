/* The YRC1000 application: the portable core (peg/core.h) on MotoPlus.
 *
 * mpUsrRoot starts one task, peg_task, that wakes on every tick of the controller's
 * interpolation clock (mpClkAnnounce; PEG_TICK_MS, 4 ms on the YRC1000). On each tick:
 *   1. read the pose (feedback pulses -> joint angles -> tool pose, MP_COORD) and the wrist
 *      force (mpFcsGetForceData), in the hole frame;
 *   2. answer a RUN once it has acted for PEG_REPLY_TICKS ticks (8 ms; a command is read at
 *      most a tick after it arrives, so it is answered within about 12 ms, inside the PC's
 *      reply timeout) after the controller's own checks (workspace, tilt, measured force);
 *   3. follow a RESET's motion; when it arrives, start impedance control centred there;
 *   4. the watchdog (peg_core_poll): no command for 3 periods while running -> reference 0;
 *   5. unless a RUN is in flight, read at most PEG_RECEIVE_BUDGET datagrams (mpSelect with
 *      no wait, mpRecvFrom): each goes through peg_core_receive; a RUN sets the reference
 *      force (mpFcsSetReferenceForce) and ends the reading.
 *
 * Everything is static: no allocation once the task runs. Settings below are compile-time
 * (docs/controller.md lists them with their units and where they come from). */
#include "motoPlus.h"

#include <string.h>

#include "peg/core.h"
#include "peg/units.h"

#ifndef PEG_PORT
#define PEG_PORT 10040
#endif
#ifndef PEG_PC_ADDRESS
#define PEG_PC_ADDRESS 0xC0A8FF0Au /* 192.168.255.10: the PC on the robot network */
#endif
#ifndef PEG_TICK_MS
#define PEG_TICK_MS 4        /* the interpolation clock's period */
#endif
#define PEG_REPLY_TICKS 2    /* a RUN is answered after acting this many ticks */
#define PEG_GROUP 0          /* robot R1 */
#define PEG_TOOL 1           /* tool 1: the peg tip */
#define PEG_USER_FRAME 1     /* user frame 1: the hole frame (taught) */
/* The hole frame's origin in the robot base frame, µm, with its axes parallel to the base
 * frame's (taught: docs/controller.md, "First power-on"). */
#ifndef PEG_HOLE_ORIGIN_UM
#define PEG_HOLE_ORIGIN_UM {0L, 0L, 0L}
#endif
/* Impedance coefficients for mpFcsStartImp, in the API's integer units (docs/controller.md). */
#ifndef PEG_IMP_M
#define PEG_IMP_M {10, 10, 10, 10, 10, 10}
#endif
#ifndef PEG_IMP_D
#define PEG_IMP_D {500, 500, 500, 50, 50, 50}
#endif
#ifndef PEG_IMP_K
#define PEG_IMP_K {2000, 2000, 0, 200, 200, 200}
#endif
#define PEG_MOVE_SPEED_TENTH_MM_PER_S 100 /* 10 mm/s to a RESET pose */

static peg_core core;
static peg_sensors sensors;
static uint8_t rx[2048];
static uint8_t tx[PEG_STATE_SIZE];
static int sock = -1;
static int run_pending = 0;
static unsigned run_ticks = 0;
static int moving = 0;
static uint32_t session_counter = 0;

static uint32_t session_number(void *ctx)
{
    /* unique per link: the clock and a counter (the tags' security is the key's, not this) */
    (void)ctx;
    session_counter++;
    return ((uint32_t)mpGetRtc() * 2654435761u) ^ (session_counter * 40503u);
}

static uint64_t now_ns(void)
{
    return (uint64_t)(uint32_t)mpGetRtc() * 1000000ull;
}

static void apply_reference(void)
{
    MP_FCS_AXES_DATA fref;
    int i, bad = 0;
    for (i = 0; i < 6; i++) {
        fref[i] = (int)peg_to_counts(core.reference[i], i < 3 ? PEG_FCS_COUNTS_PER_N : PEG_FCS_COUNTS_PER_NM, &bad);
    }
    if (bad) { /* cannot happen within the limits; never send a saturated force */
        memset(fref, 0, sizeof fref);
    }
    (void)mpFcsSetReferenceForce(MP_FCS_R1ID, fref);
}

static int sense(peg_sensors *s)
{
    static const long origin[3] = PEG_HOLE_ORIGIN_UM;
    MP_CTRL_GRP_SEND_DATA grp;
    MP_FB_PULSE_POS_RSP_DATA fb;
    long pulse[MP_GRP_AXES_NUM], angle[MP_GRP_AXES_NUM];
    MP_COORD c;
    BITSTRING fig = 0;
    MP_FCS_AXES_DATA f;
    int i;
    memset(s, 0, sizeof *s);
    grp.sCtrlGrp = PEG_GROUP;
    if (mpGetFBPulsePos(&grp, &fb) != 0 || mpConvFBPulseToPulse(PEG_GROUP, fb.lPos, pulse) != 0 ||
        mpConvPulseToAngle(PEG_GROUP, pulse, angle) != 0 ||
        mpConvAxesToCartPos(PEG_GROUP, angle, PEG_TOOL, &fig, &c) != 0 ||
        mpFcsGetForceData(MP_FCS_R1ID, FCS_USER_TYPE, PEG_USER_FRAME, f) != E_FCS_SUCCESS) {
        s->fault = 1;
        return -1;
    }
    s->pose[0] = peg_from_counts((int32_t)(c.x - origin[0]), PEG_UM_PER_MM);
    s->pose[1] = peg_from_counts((int32_t)(c.y - origin[1]), PEG_UM_PER_MM);
    s->pose[2] = peg_from_counts((int32_t)(c.z - origin[2]), PEG_UM_PER_MM);
    s->pose[3] = peg_from_counts((int32_t)c.rx, PEG_TENTH_MDEG_PER_DEG);
    s->pose[4] = peg_from_counts((int32_t)c.ry, PEG_TENTH_MDEG_PER_DEG);
    s->pose[5] = peg_from_counts((int32_t)c.rz, PEG_TENTH_MDEG_PER_DEG);
    for (i = 0; i < 6; i++) {
        s->wrench[i] = peg_from_counts(f[i], i < 3 ? PEG_FCS_COUNTS_PER_N : PEG_FCS_COUNTS_PER_NM);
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
    to.sin_port = htons(core.reply_to.port);
    to.sin_addr.s_addr = htonl(core.reply_to.ip);
    (void)mpSendTo(sock, (const char *)tx, (int)sizeof tx, 0, (struct sockaddr *)&to, (int)sizeof to);
}

static void start_move(void)
{
    static const long origin[3] = PEG_HOLE_ORIGIN_UM;
    MP_TARGET target;
    MP_SPEED speed;
    int bad = 0;
    (void)mpFcsEndImp(MP_FCS_R1ID);
    memset(&target, 0, sizeof target);
    memset(&speed, 0, sizeof speed);
    target.id = 1;
    target.intp = MP_MOVL_TYPE;
    target.dst.coord.x = origin[0] + peg_to_counts(core.start_pose[0], PEG_UM_PER_MM, &bad);
    target.dst.coord.y = origin[1] + peg_to_counts(core.start_pose[1], PEG_UM_PER_MM, &bad);
    target.dst.coord.z = origin[2] + peg_to_counts(core.start_pose[2], PEG_UM_PER_MM, &bad);
    target.dst.coord.rx = peg_to_counts(core.start_pose[3], PEG_TENTH_MDEG_PER_DEG, &bad);
    target.dst.coord.ry = peg_to_counts(core.start_pose[4], PEG_TENTH_MDEG_PER_DEG, &bad);
    target.dst.coord.rz = peg_to_counts(core.start_pose[5], PEG_TENTH_MDEG_PER_DEG, &bad);
    if (bad) { /* the core checked the box; a saturated target is never sent */
        moving = 0;
        return;
    }
    speed.v = PEG_MOVE_SPEED_TENTH_MM_PER_S;
    (void)mpMotSetCoord(PEG_GROUP, MP_BASE_TYPE, 0);
    (void)mpMotSetTool(PEG_GROUP, PEG_TOOL);
    (void)mpMotSetSpeed(PEG_GROUP, &speed);
    (void)mpMotTargetClear(1u << PEG_GROUP, 0);
    (void)mpMotTargetSend(1u << PEG_GROUP, &target, NO_WAIT);
    (void)mpMotStart(0);
    moving = 1;
}

static void follow_move(void)
{
    static MP_FCS_AXES_DATA m = PEG_IMP_M, d = PEG_IMP_D, k = PEG_IMP_K;
    int done = 0;
    if (!moving || mpMotTargetReceive(PEG_GROUP, 1, &done, NO_WAIT, 0) != 0 || done != 1) {
        return;
    }
    moving = 0;
    (void)mpMotStop(0);
    /* impedance control centred at the start pose, target forces in the hole frame */
    if (mpFcsStartImp(MP_FCS_R1ID, m, d, k, FCS_USER_TYPE, PEG_USER_FRAME, FCS_CART_AXES_MASK, 0) == E_FCS_SUCCESS) {
        peg_core_move_done(&core);
    } else {
        core.state = PEG_FAULT;
    }
}

static void read_commands(void)
{
    unsigned k;
    for (k = 0; k < PEG_RECEIVE_BUDGET; k++) {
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
        src.ip = ntohl(from.sin_addr.s_addr);
        src.port = ntohs(from.sin_port);
        act = peg_core_receive(&core, rx, (size_t)n, src, now_ns());
        if (act == PEG_DO_MOVE) {
            if (!moving) {
                start_move();
            }
            reply(); /* MOVING until it arrives; the PC resends RESET */
        } else if (act == PEG_DO_RUN) {
            apply_reference();
            run_pending = 1; /* answered once it has acted for PEG_REPLY_TICKS ticks */
            run_ticks = 0;
            return;
        } else if (act == PEG_DO_REPLY) {
            apply_reference();
            reply();
        }
        if (peg_core_poll(&core, now_ns())) {
            apply_reference();
        }
    }
}

static int peg_task(int a1, int a2, int a3, int a4, int a5, int a6, int a7, int a8, int a9, int a10)
{
    peg_config cfg;
    struct sockaddr_in addr;
    MP_FCS_AXES_DATA offset;
    (void)a1; (void)a2; (void)a3; (void)a4; (void)a5; (void)a6; (void)a7; (void)a8; (void)a9; (void)a10;
    peg_config_defaults(&cfg);
    cfg.peer_ip = PEG_PC_ADDRESS;
    if (peg_core_init(&core, &cfg, session_number, NULL) != NULL) {
        return -1; /* a compile-time setting outside the maxima: never run */
    }
    sock = mpSocket(AF_INET, SOCK_DGRAM, 0);
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons(PEG_PORT);
    addr.sin_addr.s_addr = htonl(INADDR_ANY);
    if (sock < 0 || mpBind(sock, (struct sockaddr *)&addr, (int)sizeof addr) < 0) {
        return -1;
    }
    (void)mpFcsStartMeasuring(MP_FCS_R1ID, 100, offset);
    for (;;) {
        (void)mpClkAnnounce(MP_INTERPOLATION_CLK);
        (void)sense(&sensors);
        if (run_pending && ++run_ticks >= PEG_REPLY_TICKS) {
            peg_core_period_done(&core, &sensors);
            if (core.state == PEG_FAULT) {
                apply_reference(); /* the controller's own stop: zero force */
            }
            reply();
            run_pending = 0;
        }
        follow_move();
        if (peg_core_poll(&core, now_ns())) {
            apply_reference();
        }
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
    (void)mpCreateTask(MP_PRI_TIME_NORMAL, MP_STACK_SIZE, peg_task, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10);
    mpExitUsrRoot;
}
