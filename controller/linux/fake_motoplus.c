/* A fake MotoPlus library for Linux whose robot is the task's MuJoCo model, so that the
 * YRC1000 application itself (motoplus/peg_motoplus.c, unchanged) runs here:
 * peg-robot-emulator backend=motoplus.
 *
 * What it fakes, with what:
 * - tasks: mpCreateTask starts a POSIX thread; sockets: POSIX sockets on 127.0.0.1 (the
 *   port of mpBind is replaced by --port, 0 for a free one, printed when bound);
 * - time: mpGetRtc is ms since start; mpClkAnnounce sleeps to the next interpolation tick
 *   (PEG_TICK_MS) and, while impedance control is on, steps the model through that tick
 *   with the reference force (position hold freezes it, as peg-robot-emulator does);
 * - the arm: the feedback "pulses" carry the model's joint values, and mpConvAxesToCartPos
 *   gives the tip's pose in the hole frame (µm, 0.0001 deg) from the model itself;
 * - force control: mpFcsGetForceData reads the wrist sensor, mpFcsSetReferenceForce sets
 *   the commanded wrench, in PEG_FCS_COUNTS_PER_N / _NM; a physics failure fails the read;
 * - motion: a MOVL target is reached at the next tick (placed as the emulator places it).
 *
 *   peg-motoplus-sim --model task.mjb [--port 0] [--substeps 40] [--period-us 10000]
 *       [--max-penetration-um 20] [--height-mm 1]
 *
 * Stopped by SIGINT/SIGTERM: prints the core's counters as peg-robot-emulator does. */
#define _POSIX_C_SOURCE 200809L

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "motoPlus.h"
#include "peg/core.h"
#include "peg/units.h"
#include "sim_robot.h"

#ifndef PEG_TICK_MS
#define PEG_TICK_MS 4
#endif

const peg_core *peg_motoplus_core(void);

static sim_robot robot;
static int port_override = 0;
static int substeps_per_tick = 16;
static int impedance_on = 0;
static int physics_failed = 0;
static double wrench[6];
static double target_pose[6];
static int target_pending = 0;
static uint64_t start_ns = 0;
static uint64_t next_tick_ns = 0;

static uint64_t clock_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000ull + (uint64_t)t.tv_nsec;
}

/* --- tasks and time ------------------------------------------------------------------------ */
typedef struct {
    FUNCPTR entry;
    int args[10];
} task_start;

static task_start the_task;

static void *run_task(void *arg)
{
    task_start *t = (task_start *)arg;
    t->entry(t->args[0], t->args[1], t->args[2], t->args[3], t->args[4], t->args[5], t->args[6], t->args[7],
             t->args[8], t->args[9]);
    return NULL;
}

int mpCreateTask(int priority, int stack_size, FUNCPTR entry, int a1, int a2, int a3, int a4, int a5, int a6,
                 int a7, int a8, int a9, int a10)
{
    pthread_t tid;
    (void)priority;
    (void)stack_size;
    the_task.entry = entry;
    the_task.args[0] = a1; the_task.args[1] = a2; the_task.args[2] = a3; the_task.args[3] = a4;
    the_task.args[4] = a5; the_task.args[5] = a6; the_task.args[6] = a7; the_task.args[7] = a8;
    the_task.args[8] = a9; the_task.args[9] = a10;
    if (pthread_create(&tid, NULL, run_task, &the_task) != 0) return -1;
    pthread_detach(tid);
    return 1;
}

int mpGetRtc(void)
{
    return (int)((clock_ns() - start_ns) / 1000000ull);
}

static uint64_t physics_ns = 0; /* wall time the model has been stepped up to */

int mpClkAnnounce(int clock)
{
    struct timespec t;
    const uint64_t tick = (uint64_t)PEG_TICK_MS * 1000000ull;
    uint64_t now = clock_ns();
    (void)clock;
    if (next_tick_ns == 0 || now > next_tick_ns + 4u * tick) {
        next_tick_ns = now; /* late by more than a few ticks: a new schedule */
    }
    next_tick_ns += tick;
    if (next_tick_ns > now) {
        uint64_t wait = next_tick_ns - now;
        t.tv_sec = (time_t)(wait / 1000000000ull);
        t.tv_nsec = (long)(wait % 1000000000ull);
        nanosleep(&t, NULL);
    }
    now = clock_ns();
    if (target_pending) { /* the MOVL arrives within a tick */
        robot_place(&robot, target_pose);
        target_pending = 0;
        physics_failed = 0;
        physics_ns = now;
    } else if (impedance_on && !physics_failed) {
        /* the model keeps up with the wall clock, whole ticks at a time (at most 25 at
         * once): a tick this process woke late for is stepped, not lost */
        unsigned n = 0;
        if (physics_ns == 0 || now - physics_ns > 25u * tick) physics_ns = now - tick;
        while (physics_ns + tick <= now && n < 25u) {
            physics_ns += tick;
            n++;
        }
        if (n > 0) physics_failed = robot_steps(&robot, wrench, substeps_per_tick * (int)n);
    } else {
        physics_ns = now; /* holding: the model is frozen, time does not accumulate */
    }
    return 0;
}

/* --- sockets ------------------------------------------------------------------------------- */
int mpSocket(int domain, int type, int protocol)
{
    return socket(domain, type, protocol);
}

int mpBind(int s, struct sockaddr *name, int namelen)
{
    struct sockaddr_in a;
    socklen_t len = sizeof a;
    (void)name;
    (void)namelen;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)port_override);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (bind(s, (struct sockaddr *)&a, sizeof a) != 0) return -1;
    getsockname(s, (struct sockaddr *)&a, &len);
    printf("peg-motoplus-sim: listening on 127.0.0.1:%u (the MotoPlus application on a fake MotoPlus)\n",
           (unsigned)ntohs(a.sin_port));
    fflush(stdout);
    return 0;
}

int mpRecvFrom(int s, char *buf, int len, int flags, struct sockaddr *from, int *fromlen)
{
    socklen_t l = (socklen_t)*fromlen;
    int n = (int)recvfrom(s, buf, (size_t)len, flags, from, &l);
    *fromlen = (int)l;
    return n;
}

int mpSendTo(int s, const char *buf, int len, int flags, struct sockaddr *to, int tolen)
{
    return (int)sendto(s, buf, (size_t)len, flags, to, (socklen_t)tolen);
}

int mpSelect(int width, fd_set *read_fds, fd_set *write_fds, fd_set *except_fds, struct timeval *timeout)
{
    return select(width, read_fds, write_fds, except_fds, timeout);
}

STATUS mpClose(int fd)
{
    return close(fd);
}

/* --- the arm: joints in, the tip's pose out ------------------------------------------------- */
LONG mpGetFBPulsePos(MP_CTRL_GRP_SEND_DATA *send, MP_FB_PULSE_POS_RSP_DATA *rsp)
{
    int i;
    (void)send;
    memset(rsp, 0, sizeof *rsp);
    for (i = 0; i < NJ; i++) rsp->lPos[i] = (LONG)llround(robot.d->qpos[robot.qpos[i]] * 1e6);
    return 0;
}

int mpConvFBPulseToPulse(unsigned int grp_no, long fbpulse[MP_GRP_AXES_NUM], long pulse[MP_GRP_AXES_NUM])
{
    (void)grp_no;
    memcpy(pulse, fbpulse, sizeof(long) * MP_GRP_AXES_NUM);
    return 0;
}

int mpConvPulseToAngle(unsigned int grp_no, long pulse[MP_GRP_AXES_NUM], long angle[MP_GRP_AXES_NUM])
{
    (void)grp_no;
    memcpy(angle, pulse, sizeof(long) * MP_GRP_AXES_NUM);
    return 0;
}

int mpConvAxesToCartPos(unsigned int grp_no, long angle[MP_GRP_AXES_NUM], unsigned int tool_no, BITSTRING *fig_ctrl,
                        MP_COORD *coord)
{
    peg_sensors s;
    (void)grp_no;
    (void)angle; /* the model's own kinematics: the tip site of the present state */
    (void)tool_no;
    *fig_ctrl = 0;
    memset(&s, 0, sizeof s);
    robot_sense(&robot, &s);
    memset(coord, 0, sizeof *coord);
    coord->x = peg_to_counts(s.pose[0], PEG_UM_PER_MM, NULL);
    coord->y = peg_to_counts(s.pose[1], PEG_UM_PER_MM, NULL);
    coord->z = peg_to_counts(s.pose[2], PEG_UM_PER_MM, NULL);
    coord->rx = peg_to_counts(s.pose[3], PEG_TENTH_MDEG_PER_DEG, NULL);
    coord->ry = peg_to_counts(s.pose[4], PEG_TENTH_MDEG_PER_DEG, NULL);
    coord->rz = peg_to_counts(s.pose[5], PEG_TENTH_MDEG_PER_DEG, NULL);
    return 0;
}

/* --- force control --------------------------------------------------------------------------- */
int mpFcsStartMeasuring(MP_FCS_ROB_ID rob_id, int reset_time, MP_FCS_AXES_DATA offset_data)
{
    (void)rob_id;
    (void)reset_time;
    memset(offset_data, 0, sizeof(MP_FCS_AXES_DATA));
    return E_FCS_SUCCESS;
}

int mpFcsGetForceData(MP_FCS_ROB_ID rob_id, int coord_type, int uf_no, MP_FCS_AXES_DATA sens_data)
{
    peg_sensors s;
    int i;
    (void)rob_id;
    (void)coord_type;
    (void)uf_no;
    if (physics_failed) return -18; /* acquisition failure of sensor data */
    memset(&s, 0, sizeof s);
    robot_sense(&robot, &s);
    for (i = 0; i < 6; i++) {
        sens_data[i] = (int)peg_to_counts(s.wrench[i], i < 3 ? PEG_FCS_COUNTS_PER_N : PEG_FCS_COUNTS_PER_NM, NULL);
    }
    return E_FCS_SUCCESS;
}

int mpFcsStartImp(MP_FCS_ROB_ID rob_id, MP_FCS_AXES_DATA m, MP_FCS_AXES_DATA d, MP_FCS_AXES_DATA k, int coord_type,
                  int uf_no, BITSTRING cart_axes, BITSTRING option_ctrl)
{
    (void)rob_id; (void)m; (void)d; (void)k; (void)coord_type; (void)uf_no; (void)cart_axes; (void)option_ctrl;
    impedance_on = 1; /* the model's springs, centred where the move placed the peg */
    return E_FCS_SUCCESS;
}

int mpFcsSetReferenceForce(MP_FCS_ROB_ID rob_id, MP_FCS_AXES_DATA fref_data)
{
    int i;
    (void)rob_id;
    for (i = 0; i < 6; i++) {
        wrench[i] = peg_from_counts(fref_data[i], i < 3 ? PEG_FCS_COUNTS_PER_N : PEG_FCS_COUNTS_PER_NM);
    }
    robot_set_wrench(&robot, wrench);
    return E_FCS_SUCCESS;
}

int mpFcsEndImp(MP_FCS_ROB_ID rob_id)
{
    (void)rob_id;
    impedance_on = 0;
    return E_FCS_SUCCESS;
}

/* --- motion ---------------------------------------------------------------------------------- */
int mpMotStart(int options) { (void)options; return 0; }
int mpMotStop(int options) { (void)options; return 0; }
int mpMotTargetClear(CTRLG_T grp, int options) { (void)grp; (void)options; return 0; }
int mpMotSetCoord(int grp_no, MP_COORD_TYPE type, int aux) { (void)grp_no; (void)type; (void)aux; return 0; }
int mpMotSetTool(int grp_no, int tool_no) { (void)grp_no; (void)tool_no; return 0; }
int mpMotSetSpeed(int grp_no, MP_SPEED *spd) { (void)grp_no; (void)spd; return 0; }

static int target_id = 0;

int mpMotTargetSend(CTRLG_T grp, MP_TARGET *target, int timeout)
{
    (void)grp;
    (void)timeout;
    target_pose[0] = peg_from_counts((int32_t)target->dst.coord.x, PEG_UM_PER_MM);
    target_pose[1] = peg_from_counts((int32_t)target->dst.coord.y, PEG_UM_PER_MM);
    target_pose[2] = peg_from_counts((int32_t)target->dst.coord.z, PEG_UM_PER_MM);
    target_pose[3] = peg_from_counts((int32_t)target->dst.coord.rx, PEG_TENTH_MDEG_PER_DEG);
    target_pose[4] = peg_from_counts((int32_t)target->dst.coord.ry, PEG_TENTH_MDEG_PER_DEG);
    target_pose[5] = peg_from_counts((int32_t)target->dst.coord.rz, PEG_TENTH_MDEG_PER_DEG);
    target_id = target->id;
    target_pending = 1;
    return 0;
}

int mpMotTargetReceive(int grp_no, int id, int *recv_id, int timeout, int options)
{
    (void)grp_no;
    (void)timeout;
    (void)options;
    if (target_pending || id != target_id) return -1; /* still on its way */
    *recv_id = id;
    return 0;
}

/* --- the program ------------------------------------------------------------------------------ */
static double number(const char *flag, const char *text)
{
    char *end = NULL;
    double v = strtod(text, &end);
    if (end == text || *end != '\0' || !isfinite(v)) {
        fprintf(stderr, "peg-motoplus-sim: %s %s is invalid: expected a number\n", flag, text);
        exit(2);
    }
    return v;
}

int main(int argc, char **argv)
{
    const char *model = NULL;
    int substeps = 40, i, sig;
    double period_us = 10000.0, max_penetration_um = 1e9, height_mm = 1.0;
    double start[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    sigset_t stop;
    const peg_core *c;
    for (i = 1; i + 1 < argc; i += 2) {
        if (strcmp(argv[i], "--model") == 0) model = argv[i + 1];
        else if (strcmp(argv[i], "--port") == 0) port_override = (int)number(argv[i], argv[i + 1]);
        else if (strcmp(argv[i], "--substeps") == 0) substeps = (int)number(argv[i], argv[i + 1]);
        else if (strcmp(argv[i], "--period-us") == 0) period_us = number(argv[i], argv[i + 1]);
        else if (strcmp(argv[i], "--max-penetration-um") == 0) max_penetration_um = number(argv[i], argv[i + 1]);
        else if (strcmp(argv[i], "--height-mm") == 0) height_mm = number(argv[i], argv[i + 1]);
        else break;
    }
    if (i != argc || model == NULL || port_override < 0 || port_override > 65535 || substeps < 1 ||
        period_us < PEG_TICK_MS * 1000.0) {
        fprintf(stderr, "usage: peg-motoplus-sim --model FILE.mjb [--port N] [--substeps N] [--period-us N] "
                        "[--max-penetration-um P] [--height-mm H]\n");
        return 2;
    }
    substeps_per_tick = (int)lround(substeps * PEG_TICK_MS * 1000.0 / period_us);
    if (substeps_per_tick < 1) substeps_per_tick = 1;
    sigemptyset(&stop);
    sigaddset(&stop, SIGINT);
    sigaddset(&stop, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &stop, NULL); /* the task thread inherits the mask: main takes them */
    robot_open(&robot, model, substeps, max_penetration_um, NULL, NULL);
    start[2] = height_mm;
    robot_place(&robot, start);
    start_ns = clock_ns();
    mpUsrRoot(0, 0, 0, 0, 0, 0, 0, 0, 0, 0);
    sigwait(&stop, &sig);
    c = peg_motoplus_core();
    printf("peg-motoplus-sim: stopped; counters {'received': %u, 'replies': %u, 'start_link': %u, 'reset': %u, "
           "'run': %u, 'hold': %u, 'watchdog_trips': %u, 'foreign': %u, 'old_seq': %u, 'limit_hit': %u, "
           "'faults': %u}; max |applied wrench| [%g, %g, %g, %g, %g, %g] (N, N·m)\n",
           c->counts.received, c->counts.replies, c->counts.start_link, c->counts.modes[PEG_MODE_RESET],
           c->counts.modes[PEG_MODE_RUN], c->counts.modes[PEG_MODE_HOLD], c->counts.watchdog_trips,
           c->counts.foreign, c->counts.old_seq, c->counts.limit_hit, c->counts.faults, robot.max_abs_applied[0],
           robot.max_abs_applied[1], robot.max_abs_applied[2], robot.max_abs_applied[3], robot.max_abs_applied[4],
           robot.max_abs_applied[5]);
    fflush(stdout);
    _exit(0);
}
