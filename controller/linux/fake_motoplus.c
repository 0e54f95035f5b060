/* A fake MotoPlus library for Linux whose robot is the task's MuJoCo model, so that the
 * YRC1000 application itself (motoplus/peg_motoplus.c, unchanged) runs here:
 * peg-robot-emulator backend=motoplus.
 *
 * Each call behaves as public MotoPlus code uses it (MotoROS2, the ROS-Industrial motoman
 * driver, pymotoplus, MotoPlus samples: docs/controller.md, "The fake MotoPlus", names the
 * source of each). It is written from those, not from the application: its orientations
 * are its own quaternion code (MotoROS2's MP_COORD -> quaternion), not the application's
 * rotation helpers. Where no public source says, the behaviour is marked ASSUMPTION and,
 * where more than one reading is plausible, chosen on the command line.
 *
 * - time: mpGetRtc() is the length of one tick in ms (PEG_TICK_MS, 4), tickGet() the ticks
 *   since start; mpClkAnnounce blocks to the next tick. Ticks are never skipped: a late
 *   wake-up runs the next tick at once (the tick count, not the wall clock, is the time, as
 *   on a real-time controller), and every event is printed with its tick ("fake: tick N:");
 * - the arm: the feedback "pulses" carry the model's joint values; mpConvAxesToCartPos gives
 *   the tool pose in the base frame (µm, 0.0001 deg), the tool pointing down at rx 180 deg
 *   when the peg is aligned with the hole (the model's orientation 0);
 * - motion: a MOVL target is reached along a straight line (and the shortest rotation) at
 *   the MP_SPEED given, one step a tick; mpMotTargetReceive reports it only once arrived;
 * - force control: mpFcsStartImp sets the model's impedance (gains from K and D, the mass
 *   from M) centred where the arm is, in the user frame the model's axes represent (other
 *   frames: an error); mpFcsEndImp ends it (position hold: the model is frozen); the model
 *   is stepped with the reference force only while impedance control is on;
 * - variables: D variables, kept in --variables FILE across restarts ("reboots");
 * - status: e-stop toggled by SIGUSR1, servo on, alarms raised by mpSetAlarm.
 *
 *   peg-motoplus-sim --model task.mjb [--port 0] [--substeps 40] [--period-us 10000]
 *       [--max-penetration-um 20] [--height-mm 1] [--variables FILE] [--user-frame 1]
 *       [--tool 1] [--true-counts-per-n 100] [--true-counts-per-nm 1000]
 *       [--sensor-counts-per-n N] [--sensor-counts-per-nm N] [--fail-start-imp 0|1]
 *       [--fail-reference-after N]
 *
 * Stopped by SIGINT/SIGTERM: prints the core's counters as peg-robot-emulator does. */
#define _POSIX_C_SOURCE 200809L

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "motoPlus.h"
#include "peg/core.h"
#include "sim_robot.h"

#ifndef PEG_TICK_MS
#define PEG_TICK_MS 4
#endif

/* E_FCS_* return codes (public: the header rebuilt in the CRCL repository). */
#define E_FCS_MOVE_BUSY (-5)
#define E_FCS_UNREGIST_USER_FRAME (-7)
#define E_FCS_AX_IMP_MODE_START (-9)
#define E_FCS_AX_IMP_MODE_END (-10)
#define E_FCS_ARGUMENT_RANGE_OUTSIDE (-17)
#define E_FCS_DATA_ACQ_FAILURE (-18)

#define N_VARS 1000 /* D000-D999 (ASSUMPTION: the count the fake keeps) */
#define QUEUE 8

const peg_core *peg_motoplus_core(void);

static const double PI = 3.14159265358979323846;
static const char *const JOINT_NAMES[NJ] = {"slide_x", "slide_y", "slide_z", "hinge_x", "hinge_y", "hinge_z"};

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER; /* the status the signal thread changes */
static sim_robot robot;
static int port_override = 0;
static int substeps_per_tick = 16;
static uint64_t tick = 0;       /* ticks since start */
static uint64_t start_ns = 0;
static int estop = 0, user_alarm = 0;
/* force control */
static int impedance_on = 0, physics_failed = 0;
static unsigned start_imp_calls = 0, end_imp_calls = 0;
static double wrench[6];
static double max_force_norm = 0.0; /* the largest applied force norm, N (true scale) */
/* ASSUMPTION (no public source gives the scale of mpFcsSetReferenceForce / mpFcsGetForceData):
 * the reference's counts per N and N m (--true-counts-per-n/-nm), and the sensor data's
 * (--sensor-counts-per-n/-nm: by default the same, the one-scale reading; another value is
 * the reading where the two differ). */
static double ref_cpn = 100.0, ref_cpnm = 1000.0, sens_cpn = -1.0, sens_cpnm = -1.0;
static int user_frame = 1, tool_no = 1, fail_start_imp = 0;
static long fail_reference_after = -1, reference_calls = 0;
static int model_dof[NJ], model_imp[NJ];
/* motion */
typedef struct {
    int id;
    double p0[3], p1[3];
    double q0[4], q1[4];
    long n, k;
} segment;
static MP_COORD_TYPE coord_type = MP_BASE_TYPE;
static int speed_tool = 1;
static MP_SPEED speed;
static MP_TARGET queue[QUEUE];
static int queued = 0, running = 0, have_segment = 0, reached_id = 0;
static segment seg;
/* variables */
static LONG vars[N_VARS];
static const char *vars_path = NULL;

/* A line on stdout, flushed: the tests read the events as they come. */
static void say(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vprintf(fmt, ap);
    va_end(ap);
    fflush(stdout);
}

static uint64_t clock_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000ull + (uint64_t)t.tv_nsec;
}

/* --- orientations: quaternions (w, x, y, z) ---------------------------------------------------- */
/* MP_COORD rx, ry, rz (deg) -> quaternion, as MotoROS2 (src/Quaternion_Conversion.c) builds it. */
static void quat_of_euler(const double e_deg[3], double q[4])
{
    double c1 = cos(e_deg[0] * PI / 360.0), s1 = sin(e_deg[0] * PI / 360.0);
    double c2 = cos(e_deg[1] * PI / 360.0), s2 = sin(e_deg[1] * PI / 360.0);
    double c3 = cos(e_deg[2] * PI / 360.0), s3 = sin(e_deg[2] * PI / 360.0);
    q[1] = s1 * c2 * c3 - c1 * s2 * s3;
    q[2] = c1 * s2 * c3 + s1 * c2 * s3;
    q[3] = c1 * c2 * s3 - s1 * s2 * c3;
    q[0] = c1 * c2 * c3 + s1 * s2 * s3;
}

/* Its inverse (the rotation matrix's rx = atan2(m32, m33), ry = asin(-m31), rz = atan2(m21, m11)). */
static void euler_of_quat(const double q[4], double e_deg[3])
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double m31 = 2.0 * (x * z - w * y), m32 = 2.0 * (y * z + w * x), m33 = 1.0 - 2.0 * (x * x + y * y);
    double m21 = 2.0 * (x * y + w * z), m11 = 1.0 - 2.0 * (y * y + z * z);
    double s = -m31;
    s = s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s);
    e_deg[0] = atan2(m32, m33) * (180.0 / PI);
    e_deg[1] = asin(s) * (180.0 / PI);
    e_deg[2] = atan2(m21, m11) * (180.0 / PI);
}

/* The model's hinge angles (hinge_x, then hinge_y, then hinge_z on one body: R = Rx Ry Rz)
 * that give the rotation q. */
static void hinges_of_quat(const double q[4], double h_deg[3])
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double m11 = 1.0 - 2.0 * (y * y + z * z), m12 = 2.0 * (x * y - w * z), m13 = 2.0 * (x * z + w * y);
    double m23 = 2.0 * (y * z - w * x), m33 = 1.0 - 2.0 * (x * x + y * y);
    double s = m13 > 1.0 ? 1.0 : (m13 < -1.0 ? -1.0 : m13);
    h_deg[0] = atan2(-m23, m33) * (180.0 / PI);
    h_deg[1] = asin(s) * (180.0 / PI);
    h_deg[2] = atan2(-m12, m11) * (180.0 / PI);
}

static void quat_mul(const double a[4], const double b[4], double out[4])
{
    double r[4];
    r[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    r[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    r[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    r[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
    memcpy(out, r, sizeof r);
}

/* The tool of this cell points straight down when the peg is aligned with the hole: rx 180
 * deg (public MotoPlus code moves a downward tool with rx = 180 * 10000, ry = rz = 0). */
static void nominal_quat(double q[4])
{
    static const double e[3] = {180.0, 0.0, 0.0};
    quat_of_euler(e, q);
}

/* The model's orientation (its roll, pitch, yaw of the tip: the same R = Rz Ry Rx) -> the tool's. */
static void tool_of_model(const double model_deg[3], double tool_deg[3])
{
    double qm[4], qn[4], qt[4];
    quat_of_euler(model_deg, qm);
    nominal_quat(qn);
    quat_mul(qm, qn, qt); /* a rotation of the peg about the base (= hole) axes */
    euler_of_quat(qt, tool_deg);
}

static void model_quat_of_tool(const double tool_deg[3], double qm[4])
{
    double qt[4], qn[4];
    quat_of_euler(tool_deg, qt);
    nominal_quat(qn);
    qn[1] = -qn[1]; qn[2] = -qn[2]; qn[3] = -qn[3];
    quat_mul(qt, qn, qm);
}

static void slerp(const double a[4], const double b0[4], double t, double out[4])
{
    double b[4], d = a[0] * b0[0] + a[1] * b0[1] + a[2] * b0[2] + a[3] * b0[3], th, s;
    int i;
    for (i = 0; i < 4; i++) b[i] = d < 0 ? -b0[i] : b0[i];
    d = fabs(d) > 1.0 ? 1.0 : fabs(d);
    th = acos(d);
    s = sin(th);
    for (i = 0; i < 4; i++) out[i] = s < 1e-12 ? a[i] + t * (b[i] - a[i]) : (sin((1 - t) * th) * a[i] + sin(t * th) * b[i]) / s;
}

/* --- tasks and time ------------------------------------------------------------------------ */
typedef struct {
    FUNCPTR entry;
    int args[10];
} task_start;

static task_start the_task;
static int task_priority = -1;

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
    (void)stack_size;
    task_priority = priority;
    the_task.entry = entry;
    the_task.args[0] = a1; the_task.args[1] = a2; the_task.args[2] = a3; the_task.args[3] = a4;
    the_task.args[4] = a5; the_task.args[5] = a6; the_task.args[6] = a7; the_task.args[7] = a8;
    the_task.args[8] = a9; the_task.args[9] = a10;
    if (pthread_create(&tid, NULL, run_task, &the_task) != 0) return ERROR;
    pthread_detach(tid);
    return 1;
}

int mpGetRtc(void)
{
    return PEG_TICK_MS; /* the tick's length, ms */
}

ULONG tickGet(void)
{
    return (ULONG)tick;
}

static void place_on_segment(void);

int mpClkAnnounce(int clock)
{
    const uint64_t period = (uint64_t)PEG_TICK_MS * 1000000ull;
    uint64_t due, now = clock_ns();
    int stopped;
    if (clock != MP_INTERPOLATION_CLK) return ERROR;
    if (tick == 0) {
        say("fake: tick 0: the mpClkAnnounce task runs at %s\n",
            task_priority == MP_PRI_IP_CLK_TAKE ? "MP_PRI_IP_CLK_TAKE" : "another priority");
    }
    due = start_ns + (tick + 1u) * period;
    if (now + 25u * period < due || due + 25u * period < now) { /* far off schedule: a new one */
        start_ns = now - tick * period;
        due = now + period;
    }
    if (due > now) {
        struct timespec t;
        t.tv_sec = (time_t)((due - now) / 1000000000ull);
        t.tv_nsec = (long)((due - now) % 1000000000ull);
        nanosleep(&t, NULL);
    }
    pthread_mutex_lock(&lock);
    tick++;
    stopped = estop;
    pthread_mutex_unlock(&lock);
    if (stopped) return 0; /* e-stop: the arm does not move */
    if (have_segment && running) {
        place_on_segment();
    } else if (impedance_on && !physics_failed) {
        double f = sqrt(wrench[0] * wrench[0] + wrench[1] * wrench[1] + wrench[2] * wrench[2]);
        if (f > max_force_norm) max_force_norm = f;
        physics_failed = robot_steps(&robot, wrench, substeps_per_tick);
    } /* else: position held, the model frozen */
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

/* --- variables ------------------------------------------------------------------------------- */
static void load_vars(void)
{
    FILE *f;
    char line[64];
    if (vars_path == NULL || (f = fopen(vars_path, "r")) == NULL) return; /* none yet: all 0 */
    while (fgets(line, sizeof line, f) != NULL) {
        unsigned idx;
        long v;
        if (sscanf(line, "D%u %ld", &idx, &v) == 2 && idx < N_VARS) vars[idx] = (LONG)v;
    }
    fclose(f);
}

static int save_vars(void)
{
    char tmp[4096];
    FILE *f;
    int i;
    if (vars_path == NULL) return 0; /* kept in memory only: a restart forgets them */
    if (snprintf(tmp, sizeof tmp, "%s.tmp", vars_path) >= (int)sizeof tmp || (f = fopen(tmp, "w")) == NULL) return -1;
    for (i = 0; i < N_VARS; i++) {
        if (vars[i] != 0) fprintf(f, "D%03d %ld\n", i, (long)vars[i]);
    }
    if (fclose(f) != 0 || rename(tmp, vars_path) != 0) return -1;
    return 0;
}

LONG mpGetVarData(MP_VAR_INFO *sData, LONG *rData, LONG num)
{
    LONG i;
    for (i = 0; i < num; i++) {
        if (sData[i].usType != MP_RESTYPE_VAR_D || sData[i].usIndex >= N_VARS) return -1;
        rData[i] = vars[sData[i].usIndex];
    }
    return 0;
}

LONG mpPutVarData(MP_VAR_DATA *sData, LONG num)
{
    LONG i;
    for (i = 0; i < num; i++) {
        if (sData[i].usType != MP_RESTYPE_VAR_D || sData[i].usIndex >= N_VARS) return -1;
    }
    for (i = 0; i < num; i++) {
        vars[sData[i].usIndex] = sData[i].ulValue;
        say("fake: tick %llu: D%03u = %ld\n", (unsigned long long)tick, (unsigned)sData[i].usIndex,
               (long)sData[i].ulValue);
    }
    return save_vars();
}

/* --- status and alarms (the I/O addresses MotoROS2 reads) --------------------------------------- */
LONG mpReadIO(MP_IO_INFO *sData, USHORT *rData, LONG num)
{
    LONG i;
    int stop, alarm;
    pthread_mutex_lock(&lock);
    stop = estop;
    alarm = user_alarm;
    pthread_mutex_unlock(&lock);
    for (i = 0; i < num; i++) {
        switch (sData[i].ulAddr) {
        case 80025uL: case 80026uL: case 80027uL: rData[i] = (USHORT)(stop ? 0 : 1); break; /* 0: pressed */
        case 50073uL: rData[i] = 1; break; /* servo on (ASSUMPTION: the e-stop leaves it on here) */
        case 50013uL: rData[i] = (USHORT)alarm; break; /* user alarm: mpSetAlarm's */
        default: rData[i] = 0; break;
        }
    }
    return 0;
}

int mpSetAlarm(short alm_code, char *alm_msg, UCHAR sub_code)
{
    if (alm_code < 8000 || alm_code > 8999) return ERROR;
    pthread_mutex_lock(&lock);
    user_alarm = 1;
    pthread_mutex_unlock(&lock);
    say("fake: tick %llu: alarm %d[%u]: %s\n", (unsigned long long)tick, (int)alm_code, (unsigned)sub_code,
           alm_msg);
    fflush(stdout);
    return 0;
}

/* --- the arm: joints in, the tool's pose out ------------------------------------------------ */
LONG mpGetFBPulsePos(MP_CTRL_GRP_SEND_DATA *send, MP_FB_PULSE_POS_RSP_DATA *rsp)
{
    int i;
    if (send->sCtrlGrp != 0) return -1;
    memset(rsp, 0, sizeof *rsp);
    for (i = 0; i < NJ; i++) rsp->lPos[i] = (LONG)llround(robot.d->qpos[robot.qpos[i]] * 1e6);
    return 0;
}

int mpConvFBPulseToPulse(unsigned int grp_no, long fbpulse[MP_GRP_AXES_NUM], long pulse[MP_GRP_AXES_NUM])
{
    if (grp_no != 0) return -1;
    memcpy(pulse, fbpulse, sizeof(long) * MP_GRP_AXES_NUM);
    return 0;
}

int mpConvPulseToAngle(unsigned int grp_no, long pulse[MP_GRP_AXES_NUM], long angle[MP_GRP_AXES_NUM])
{
    if (grp_no != 0) return -1;
    memcpy(angle, pulse, sizeof(long) * MP_GRP_AXES_NUM);
    return 0;
}

static void model_pose(double pose[6])
{
    peg_sensors s;
    memset(&s, 0, sizeof s);
    robot_sense(&robot, &s);
    memcpy(pose, s.pose, sizeof s.pose);
}

int mpConvAxesToCartPos(unsigned int grp_no, long angle[MP_GRP_AXES_NUM], unsigned int tool, BITSTRING *fig_ctrl,
                        MP_COORD *coord)
{
    double pose[6], t[3];
    (void)angle; /* the model's own kinematics: the tip of the present state */
    if (grp_no != 0 || (int)tool != tool_no) return -1; /* the peg tip is this cell's only tool */
    *fig_ctrl = 0;
    model_pose(pose);
    tool_of_model(pose + 3, t);
    memset(coord, 0, sizeof *coord);
    coord->x = lround(pose[0] * 1000.0); /* µm */
    coord->y = lround(pose[1] * 1000.0);
    coord->z = lround(pose[2] * 1000.0);
    coord->rx = lround(t[0] * 10000.0); /* 0.0001 deg */
    coord->ry = lround(t[1] * 10000.0);
    coord->rz = lround(t[2] * 10000.0);
    return 0;
}

/* --- force control --------------------------------------------------------------------------- */
static int frame_ok(int coord, int uf_no)
{
    /* the model's axes: user frame --user-frame (the hole frame), or the base frame (parallel) */
    return (coord == FCS_USER_TYPE && uf_no == user_frame) || coord == FCS_BASE_TYPE;
}

int mpFcsStartMeasuring(MP_FCS_ROB_ID rob_id, int reset_time, MP_FCS_AXES_DATA offset_data)
{
    (void)reset_time;
    if (rob_id != MP_FCS_R1ID) return -1;
    memset(offset_data, 0, sizeof(MP_FCS_AXES_DATA));
    return E_FCS_SUCCESS;
}

int mpFcsGetForceData(MP_FCS_ROB_ID rob_id, int coord, int uf_no, MP_FCS_AXES_DATA sens_data)
{
    peg_sensors s;
    int i;
    if (rob_id != MP_FCS_R1ID) return -1;
    if (!frame_ok(coord, uf_no)) return E_FCS_UNREGIST_USER_FRAME;
    if (physics_failed) return E_FCS_DATA_ACQ_FAILURE;
    memset(&s, 0, sizeof s);
    robot_sense(&robot, &s);
    for (i = 0; i < 6; i++) {
        sens_data[i] = (int)lround(s.wrench[i] * (i < 3 ? sens_cpn : sens_cpnm));
    }
    return E_FCS_SUCCESS;
}

int mpFcsStartImp(MP_FCS_ROB_ID rob_id, MP_FCS_AXES_DATA m, MP_FCS_AXES_DATA d, MP_FCS_AXES_DATA k, int coord,
                  int uf_no, BITSTRING cart_axes, BITSTRING option_ctrl)
{
    int i;
    (void)option_ctrl;
    if (rob_id != MP_FCS_R1ID) return -1;
    if (have_segment) return E_FCS_MOVE_BUSY;
    if (!frame_ok(coord, uf_no)) return E_FCS_UNREGIST_USER_FRAME;
    if (cart_axes != FCS_CART_AXES_MASK) return E_FCS_ARGUMENT_RANGE_OUTSIDE;
    for (i = 0; i < NJ; i++) {
        if (m[i] <= 0 || d[i] < 0 || k[i] < 0) return E_FCS_ARGUMENT_RANGE_OUTSIDE;
    }
    if (fail_start_imp) return E_FCS_AX_IMP_MODE_START;
    /* ASSUMPTION (no public source gives the units of M, D, K): 0.001 SI, i.e. g, mN s/m,
     * mN/m on x, y, z and 0.001 kg m^2, mN m s/rad, mN m/rad on Rx, Ry, Rz. The model's
     * impedance actuators (gainprm kp, biasprm 0, -kp, -kv) get K and D, its joints' armature
     * the mass M, and the springs are centred where the arm is now. */
    for (i = 0; i < NJ; i++) {
        double kp = 1e-3 * k[i], kv = 1e-3 * d[i], mass = 1e-3 * m[i];
        int a = model_imp[i];
        robot.m->actuator_gainprm[a * mjNGAIN] = kp;
        robot.m->actuator_biasprm[a * mjNBIAS + 1] = -kp;
        robot.m->actuator_biasprm[a * mjNBIAS + 2] = -kv;
        robot.m->dof_armature[model_dof[i]] = mass;
        robot.d->ctrl[robot.target_ctrl[i]] = robot.d->qpos[robot.qpos[i]];
    }
    memset(wrench, 0, sizeof wrench);
    robot_set_wrench(&robot, wrench);
    impedance_on = 1;
    physics_failed = 0;
    start_imp_calls++;
    say("fake: tick %llu: mpFcsStartImp %u: impedance on, K [%d %d %d %d %d %d] D [%d %d %d %d %d %d] "
           "M [%d %d %d %d %d %d]\n",
           (unsigned long long)tick, start_imp_calls, k[0], k[1], k[2], k[3], k[4], k[5], d[0], d[1], d[2], d[3],
           d[4], d[5], m[0], m[1], m[2], m[3], m[4], m[5]);
    return E_FCS_SUCCESS;
}

int mpFcsSetReferenceForce(MP_FCS_ROB_ID rob_id, MP_FCS_AXES_DATA fref_data)
{
    int i;
    if (rob_id != MP_FCS_R1ID) return -1;
    /* ASSUMPTION: a reference without impedance control is an error (the stricter reading) */
    if (!impedance_on) return E_FCS_AX_IMP_MODE_END;
    if (fail_reference_after >= 0 && reference_calls >= fail_reference_after) {
        say("fake: tick %llu: mpFcsSetReferenceForce fails (--fail-reference-after)\n", (unsigned long long)tick);
        return E_FCS_AX_IMP_MODE_END;
    }
    reference_calls++;
    for (i = 0; i < 6; i++) {
        wrench[i] = fref_data[i] / (i < 3 ? ref_cpn : ref_cpnm); /* N, N m */
    }
    robot_set_wrench(&robot, wrench);
    return E_FCS_SUCCESS;
}

int mpFcsEndImp(MP_FCS_ROB_ID rob_id)
{
    if (rob_id != MP_FCS_R1ID) return -1;
    if (impedance_on) {
        memset(wrench, 0, sizeof wrench);
        robot_set_wrench(&robot, wrench);
    }
    impedance_on = 0;
    end_imp_calls++;
    say("fake: tick %llu: mpFcsEndImp %u: impedance off, position held\n", (unsigned long long)tick,
           end_imp_calls);
    return E_FCS_SUCCESS;
}

/* --- motion ---------------------------------------------------------------------------------- */
static void begin_segment(const MP_TARGET *t)
{
    double pose[6], tool[3], ang, d, secs_lin, secs_rot, secs, v = speed.v / 10.0, vr = speed.vr / 10.0;
    int i;
    model_pose(pose);
    seg.id = t->id;
    for (i = 0; i < 3; i++) seg.p0[i] = pose[i];
    quat_of_euler(pose + 3, seg.q0);
    seg.p1[0] = t->dst.coord.x / 1000.0;
    seg.p1[1] = t->dst.coord.y / 1000.0;
    seg.p1[2] = t->dst.coord.z / 1000.0;
    tool[0] = t->dst.coord.rx / 10000.0;
    tool[1] = t->dst.coord.ry / 10000.0;
    tool[2] = t->dst.coord.rz / 10000.0;
    model_quat_of_tool(tool, seg.q1);
    d = sqrt((seg.p1[0] - seg.p0[0]) * (seg.p1[0] - seg.p0[0]) + (seg.p1[1] - seg.p0[1]) * (seg.p1[1] - seg.p0[1]) +
             (seg.p1[2] - seg.p0[2]) * (seg.p1[2] - seg.p0[2]));
    ang = fabs(seg.q0[0] * seg.q1[0] + seg.q0[1] * seg.q1[1] + seg.q0[2] * seg.q1[2] + seg.q0[3] * seg.q1[3]);
    ang = 2.0 * acos(ang > 1.0 ? 1.0 : ang) * (180.0 / PI);
    /* MP_SPEED v in 0.1 mm/s, vr in 0.1 deg/s; ASSUMPTION: vr 0 lets the rotation take the
     * translation's time (10 deg/s for a rotation alone) */
    secs_lin = d / v;
    secs_rot = vr > 0 ? ang / vr : (d > 0 ? 0.0 : ang / 10.0);
    secs = secs_lin > secs_rot ? secs_lin : secs_rot;
    seg.n = (long)ceil(secs * 1000.0 / PEG_TICK_MS - 1e-9);
    if (seg.n < 1) seg.n = 1;
    seg.k = 0;
    have_segment = 1;
    say("fake: tick %llu: MOVL %d: %.3f mm, %.3f deg in %ld ticks\n", (unsigned long long)tick, seg.id, d, ang,
           seg.n);
}

static void place_on_segment(void)
{
    double pose[6], q[4], f;
    int i;
    seg.k++;
    f = (double)seg.k / (double)seg.n;
    for (i = 0; i < 3; i++) pose[i] = seg.p0[i] + f * (seg.p1[i] - seg.p0[i]);
    slerp(seg.q0, seg.q1, f, q);
    hinges_of_quat(q, pose + 3);
    robot_place(&robot, pose); /* position control: the arm where the interpolation says */
    physics_failed = 0;
    if (seg.k >= seg.n) {
        reached_id = seg.id;
        have_segment = 0;
        say("fake: tick %llu: MOVL %d arrived\n", (unsigned long long)tick, seg.id);
        if (queued > 0) {
            MP_TARGET next = queue[0];
            memmove(queue, queue + 1, sizeof(MP_TARGET) * (size_t)(queued - 1));
            queued--;
            begin_segment(&next);
        }
    }
}

int mpMotStart(int options)
{
    (void)options;
    running = 1;
    if (!have_segment && queued > 0) {
        MP_TARGET next = queue[0];
        memmove(queue, queue + 1, sizeof(MP_TARGET) * (size_t)(queued - 1));
        queued--;
        begin_segment(&next);
    }
    return 0;
}

int mpMotStop(int options)
{
    (void)options;
    running = 0; /* the arm stops where it is */
    return 0;
}

int mpMotTargetClear(CTRLG_T grp, int options)
{
    (void)options;
    if (grp != 1u) return -1;
    queued = 0;
    have_segment = 0;
    reached_id = 0;
    return 0;
}

int mpMotSetCoord(int grp_no, MP_COORD_TYPE type, int aux)
{
    (void)aux;
    if (grp_no != 0) return -1;
    coord_type = type;
    return 0;
}

int mpMotSetTool(int grp_no, int tool)
{
    if (grp_no != 0) return -1;
    speed_tool = tool;
    return 0;
}

int mpMotSetSpeed(int grp_no, MP_SPEED *spd)
{
    if (grp_no != 0 || spd->v <= 0) return -1;
    speed = *spd;
    return 0;
}

int mpMotTargetSend(CTRLG_T grp, MP_TARGET *target, int timeout)
{
    (void)timeout;
    /* the base frame and the peg tool only; no motion under impedance control */
    if (grp != 1u || target->intp != MP_MOVL_TYPE || coord_type != MP_BASE_TYPE || speed_tool != tool_no ||
        impedance_on || queued >= QUEUE) {
        return -1;
    }
    if (reached_id == target->id) reached_id = 0;
    queue[queued++] = *target;
    return 0;
}

int mpMotTargetReceive(int grp_no, int id, int *recv_id, int timeout, int options)
{
    (void)timeout; /* ASSUMPTION: with NO_WAIT, a target not yet reached is an error return */
    (void)options;
    if (grp_no != 0 || reached_id != id) return -1;
    if (recv_id != NULL) *recv_id = id;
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
        const char *f = argv[i], *v = argv[i + 1];
        if (strcmp(f, "--model") == 0) model = v;
        else if (strcmp(f, "--port") == 0) port_override = (int)number(f, v);
        else if (strcmp(f, "--substeps") == 0) substeps = (int)number(f, v);
        else if (strcmp(f, "--period-us") == 0) period_us = number(f, v);
        else if (strcmp(f, "--max-penetration-um") == 0) max_penetration_um = number(f, v);
        else if (strcmp(f, "--height-mm") == 0) height_mm = number(f, v);
        else if (strcmp(f, "--variables") == 0) vars_path = v;
        else if (strcmp(f, "--user-frame") == 0) user_frame = (int)number(f, v);
        else if (strcmp(f, "--tool") == 0) tool_no = (int)number(f, v);
        else if (strcmp(f, "--true-counts-per-n") == 0) ref_cpn = number(f, v);
        else if (strcmp(f, "--true-counts-per-nm") == 0) ref_cpnm = number(f, v);
        else if (strcmp(f, "--sensor-counts-per-n") == 0) sens_cpn = number(f, v);
        else if (strcmp(f, "--sensor-counts-per-nm") == 0) sens_cpnm = number(f, v);
        else if (strcmp(f, "--fail-start-imp") == 0) fail_start_imp = (int)number(f, v);
        else if (strcmp(f, "--fail-reference-after") == 0) fail_reference_after = (long)number(f, v);
        else break;
    }
    if (sens_cpn < 0) sens_cpn = ref_cpn;
    if (sens_cpnm < 0) sens_cpnm = ref_cpnm;
    if (i != argc || model == NULL || port_override < 0 || port_override > 65535 || substeps < 1 ||
        period_us < PEG_TICK_MS * 1000.0 || ref_cpn <= 0 || ref_cpnm <= 0 || sens_cpn <= 0 || sens_cpnm <= 0) {
        fprintf(stderr, "usage: peg-motoplus-sim --model FILE.mjb [--port N] [--substeps N] [--period-us N] "
                        "[--max-penetration-um P] [--height-mm H] [--variables FILE] [--user-frame N] [--tool N] "
                        "[--true-counts-per-n C] [--true-counts-per-nm C] [--sensor-counts-per-n C] "
                        "[--sensor-counts-per-nm C] [--fail-start-imp 0|1] [--fail-reference-after N]\n");
        return 2;
    }
    substeps_per_tick = (int)lround(substeps * PEG_TICK_MS * 1000.0 / period_us);
    if (substeps_per_tick < 1) substeps_per_tick = 1;
    load_vars();
    sigemptyset(&stop);
    sigaddset(&stop, SIGINT);
    sigaddset(&stop, SIGTERM);
    sigaddset(&stop, SIGUSR1);
    pthread_sigmask(SIG_BLOCK, &stop, NULL); /* the task thread inherits the mask: main takes them */
    robot_open(&robot, model, substeps, max_penetration_um, NULL, NULL);
    for (i = 0; i < NJ; i++) {
        char name[64];
        int j = mj_name2id(robot.m, mjOBJ_JOINT, JOINT_NAMES[i]);
        snprintf(name, sizeof name, "impedance_%s", JOINT_NAMES[i]);
        model_imp[i] = mj_name2id(robot.m, mjOBJ_ACTUATOR, name);
        model_dof[i] = j >= 0 ? robot.m->jnt_dofadr[j] : -1;
        if (model_imp[i] < 0 || model_dof[i] < 0) {
            fprintf(stderr, "peg-motoplus-sim: the model has no %s\n", name);
            return 1;
        }
    }
    start[2] = height_mm;
    robot_place(&robot, start);
    start_ns = clock_ns();
    mpUsrRoot(0, 0, 0, 0, 0, 0, 0, 0, 0, 0);
    for (;;) {
        sigwait(&stop, &sig);
        if (sig != SIGUSR1) break;
        pthread_mutex_lock(&lock);
        estop = !estop;
        say("fake: tick %llu: e-stop %s\n", (unsigned long long)tick, estop ? "pressed" : "released");
        pthread_mutex_unlock(&lock);
        fflush(stdout);
    }
    c = peg_motoplus_core();
    printf("peg-motoplus-sim: stopped; counters {'received': %u, 'replies': %u, 'start_link': %u, 'reset': %u, "
           "'run': %u, 'hold': %u, 'watchdog_trips': %u, 'foreign': %u, 'old_seq': %u, 'limit_hit': %u, "
           "'faults': %u, 'start_imp': %u, 'end_imp': %u}; max |applied wrench| [%g, %g, %g, %g, %g, %g] (N, N·m); "
           "max applied force norm %.6g N\n",
           c->counts.received, c->counts.replies, c->counts.start_link, c->counts.modes[PEG_MODE_RESET],
           c->counts.modes[PEG_MODE_RUN], c->counts.modes[PEG_MODE_HOLD], c->counts.watchdog_trips,
           c->counts.foreign, c->counts.old_seq, c->counts.limit_hit, c->counts.faults, start_imp_calls,
           end_imp_calls, robot.max_abs_applied[0], robot.max_abs_applied[1], robot.max_abs_applied[2],
           robot.max_abs_applied[3], robot.max_abs_applied[4], robot.max_abs_applied[5], max_force_norm);
    fflush(stdout);
    _exit(0);
}
