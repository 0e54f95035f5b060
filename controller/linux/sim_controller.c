/* The controller, compiled for Linux, with the project's MuJoCo model as its robot: the
 * portable core (peg/core.h) behind a UDP socket, stepping the model through libmujoco
 * exactly as peg-robot-emulator (Python) does, so that the PC's env=hardware runs against
 * the compiled C state machine, watchdog and limits.
 *
 *   peg-controller-sim --model task.mjb [--host 127.0.0.1] [--port 10040] [--peer 127.0.0.1]
 *       [--substeps 40] [--period-us 10000] [--watchdog-periods 3] [--max-force-n 78.45]
 *       [--max-torque-nm 5] [--workspace-xy-mm 50] [--workspace-z-min-mm -30]
 *       [--workspace-z-max-mm 50] [--max-penetration-um 20] [--height-mm 1] [--key-file F]
 *       [--session-timeout-ms 2000] [--duration-s S] [--counts-per-n 1] [--counts-per-nm 1]
 *       [--commissioning 0]
 *
 * The model takes its wrench in N and N m, so its force scale is 1 count per N (and N m);
 * --counts-per-n 0 leaves the scale unset (force control refused, as on a robot without one),
 * --commissioning 1 runs with a provisional scale and the commissioning force cap.
 *
 * Prints "peg-controller-sim: listening on HOST:PORT" when ready and, when stopped
 * (SIGINT, SIGTERM or --duration-s), its counters as peg-robot-emulator does. SIGUSR1
 * toggles the emulated emergency stop. Everything is allocated before the first datagram. */
#define _POSIX_C_SOURCE 200809L

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <mujoco/mujoco.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "peg/core.h"
#include "sim_robot.h"


static volatile sig_atomic_t stop_requested = 0;
static volatile sig_atomic_t estop_toggles = 0;

static void on_stop(int sig)
{
    (void)sig;
    stop_requested = 1;
}

static void on_usr1(int sig)
{
    (void)sig;
    estop_toggles++;
}

static uint64_t now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000ull + (uint64_t)t.tv_nsec;
}

/* --- command line ------------------------------------------------------------------------ */
typedef struct {
    const char *model, *host, *peer, *key_file, *model_wider;
    int port, substeps;
    double duration_s, max_penetration_um, height_mm;
    peg_config cfg;
    sim_cell cell;
} options;

static void usage(void)
{
    fprintf(stderr, "usage: peg-controller-sim --model FILE.mjb [--host IP] [--port N] [--peer IP] "
                    "[--substeps N] [--period-us N] [--watchdog-periods N] [--max-force-n F] "
                    "[--max-torque-nm T] [--workspace-xy-mm X] [--workspace-z-min-mm Z] "
                    "[--workspace-z-max-mm Z] [--max-penetration-um P] [--height-mm H] [--key-file F] "
                    "[--session-timeout-ms N] [--duration-s S] [--counts-per-n C] [--counts-per-nm C] "
                    "[--commissioning 0|1] [--cell NAME=VALUE]... [--model-wider FILE.mjb]\n");
    exit(2);
}

static double number(const char *flag, const char *text)
{
    char *end = NULL;
    double v = strtod(text, &end);
    if (end == text || *end != '\0' || !isfinite(v)) {
        fprintf(stderr, "peg-controller-sim: %s %s is invalid: expected a number\n", flag, text);
        exit(2);
    }
    return v;
}

static int hex_digit(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static void load_key(const char *path, peg_config *cfg)
{
    char text[4097];
    size_t n, i, len = 0;
    int hi = -1;
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        fprintf(stderr, "peg-controller-sim: cannot read the key file %s (%s)\n", path, strerror(errno));
        exit(1);
    }
    n = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    for (i = 0; i < n; i++) {
        int v;
        if (text[i] == ' ' || text[i] == '\n' || text[i] == '\r' || text[i] == '\t') continue;
        v = hex_digit((unsigned char)text[i]);
        if (v < 0 || len >= PEG_KEY_MAX) {
            fprintf(stderr, "peg-controller-sim: the key in %s is invalid: expected %u to %u bytes in hex\n",
                    path, PEG_KEY_MIN, PEG_KEY_MAX);
            exit(1);
        }
        if (hi < 0) {
            hi = v;
        } else {
            cfg->key[len++] = (uint8_t)(hi * 16 + v);
            hi = -1;
        }
    }
    if (hi >= 0 || len < PEG_KEY_MIN) {
        fprintf(stderr, "peg-controller-sim: the key in %s is invalid: expected %u to %u bytes in hex\n", path,
                PEG_KEY_MIN, PEG_KEY_MAX);
        exit(1);
    }
    cfg->key_len = len;
}

static void parse(int argc, char **argv, options *o)
{
    int i;
    memset(o, 0, sizeof *o);
    peg_config_defaults(&o->cfg);
    cell_defaults(&o->cell);
    o->host = "127.0.0.1";
    o->peer = "127.0.0.1";
    o->port = 10040;
    o->substeps = 40;
    o->max_penetration_um = 1e9;
    o->height_mm = 1.0;
    o->cfg.counts_per_n = 1.0; /* the model's wrench is in N, N m */
    o->cfg.counts_per_nm = 1.0;
    for (i = 1; i + 1 < argc; i += 2) {
        const char *f = argv[i], *v = argv[i + 1];
        if (strcmp(f, "--model") == 0) o->model = v;
        else if (strcmp(f, "--host") == 0) o->host = v;
        else if (strcmp(f, "--peer") == 0) o->peer = v;
        else if (strcmp(f, "--key-file") == 0) o->key_file = v;
        else if (strcmp(f, "--port") == 0) o->port = (int)number(f, v);
        else if (strcmp(f, "--substeps") == 0) o->substeps = (int)number(f, v);
        else if (strcmp(f, "--period-us") == 0) o->cfg.period_us = (uint32_t)number(f, v);
        else if (strcmp(f, "--watchdog-periods") == 0) o->cfg.watchdog_periods = (uint32_t)number(f, v);
        else if (strcmp(f, "--session-timeout-ms") == 0) o->cfg.session_timeout_ms = (uint32_t)number(f, v);
        else if (strcmp(f, "--max-force-n") == 0) o->cfg.max_force_n = number(f, v);
        else if (strcmp(f, "--max-torque-nm") == 0) o->cfg.max_torque_nm = number(f, v);
        else if (strcmp(f, "--workspace-xy-mm") == 0) o->cfg.workspace_xy_mm = number(f, v);
        else if (strcmp(f, "--workspace-z-min-mm") == 0) o->cfg.workspace_z_min_mm = number(f, v);
        else if (strcmp(f, "--workspace-z-max-mm") == 0) o->cfg.workspace_z_max_mm = number(f, v);
        else if (strcmp(f, "--max-penetration-um") == 0) o->max_penetration_um = number(f, v);
        else if (strcmp(f, "--height-mm") == 0) o->height_mm = number(f, v);
        else if (strcmp(f, "--duration-s") == 0) o->duration_s = number(f, v);
        else if (strcmp(f, "--model-wider") == 0) o->model_wider = v;
        else if (strcmp(f, "--counts-per-n") == 0) o->cfg.counts_per_n = number(f, v);
        else if (strcmp(f, "--counts-per-nm") == 0) o->cfg.counts_per_nm = number(f, v);
        else if (strcmp(f, "--commissioning") == 0) o->cfg.commissioning = (uint8_t)number(f, v);
        else if (strcmp(f, "--cell") == 0) {
            if (cell_set(&o->cell, v) != 0) {
                fprintf(stderr, "peg-controller-sim: --cell %s is invalid: expected NAME=VALUE of the robot model\n", v);
                exit(2);
            }
        }
        else usage();
    }
    if (i != argc || o->model == NULL || o->port < 0 || o->port > 65535 || o->substeps < 1) usage();
    if (strcmp(o->peer, "any") == 0) {
        o->cfg.peer_ip = 0;
    } else {
        struct in_addr a;
        if (inet_pton(AF_INET, o->peer, &a) != 1) usage();
        o->cfg.peer_ip = ntohl(a.s_addr);
    }
    if (o->key_file != NULL) load_key(o->key_file, &o->cfg);
    if (cell_check(&o->cell) != NULL) {
        fprintf(stderr, "peg-controller-sim: --cell %s is invalid: outside its range (docs/robustness.md)\n",
                cell_check(&o->cell));
        exit(2);
    }
}

/* --- counters in peg-robot-emulator's format ---------------------------------------------- */
static void put_count(int *first, const char *name, uint32_t v)
{
    if (v == 0) return;
    printf("%s'%s': %u", *first ? "" : ", ", name, v);
    *first = 0;
}

static void print_counters(const peg_core *c, const sim_robot *r)
{
    static const char *const modes[PEG_MODE_CONFIGURE + 1] = {"", "start_link_cmd", "reset", "run", "hold",
                                                              "safe_stop", "stop_link", "configure_cmd"};
    const peg_counters *n = &c->counts;
    int first = 1, i;
    char name[40];
    printf("peg-controller-sim: stopped; counters {");
    put_count(&first, "received", n->received);
    put_count(&first, "replies", n->replies);
    put_count(&first, "foreign", n->foreign);
    put_count(&first, "foreign_safe_stop", n->foreign_safe_stop);
    put_count(&first, "stops_unlinked", n->stops_unlinked);
    put_count(&first, "stops_untracked", n->stops_untracked);
    put_count(&first, "session_timeouts", n->session_timeouts);
    put_count(&first, "not_linked", n->not_linked);
    put_count(&first, "old_seq", n->old_seq);
    put_count(&first, "start_link", n->start_link);
    put_count(&first, "start_link_refused", n->start_link_refused);
    put_count(&first, "auth_failed", n->auth_failed);
    put_count(&first, "run_refused", n->run_refused);
    put_count(&first, "reset_refused", n->reset_refused);
    put_count(&first, "refused_estop", n->refused_estop);
    put_count(&first, "limit_hit", n->limit_hit);
    put_count(&first, "rate_limited", n->rate_limited);
    put_count(&first, "watchdog_trips", n->watchdog_trips);
    put_count(&first, "faults", n->faults);
    put_count(&first, "configure", n->configure);
    put_count(&first, "config_refused", n->config_refused);
    for (i = 1; i < PEG_DECODE_REASONS; i++) {
        snprintf(name, sizeof name, "malformed_%s", peg_decode_reason((peg_decode_result)i));
        put_count(&first, name, n->malformed[i]);
    }
    for (i = PEG_MODE_RESET; i <= PEG_MODE_STOP_LINK; i++) put_count(&first, modes[i], n->modes[i]);
    printf("}; max |applied wrench| [%g, %g, %g, %g, %g, %g] (N, N·m); max applied norms %.17g N, %.17g N·m\n",
           r->max_abs_applied[0], r->max_abs_applied[1], r->max_abs_applied[2], r->max_abs_applied[3],
           r->max_abs_applied[4], r->max_abs_applied[5], r->max_applied_norm[0], r->max_applied_norm[1]);
    fflush(stdout);
}

static uint32_t urandom32(void *ctx)
{
    int fd = *(int *)ctx;
    uint32_t v = 0;
    if (fd < 0 || read(fd, &v, sizeof v) != (ssize_t)sizeof v) {
        v = (uint32_t)now_ns() * 2654435761u; /* no /dev/urandom: a clock-derived number */
    }
    return v;
}

/* The core's watchdog and session timeout, logged as peg-robot-emulator logs a trip. */
static void poll_watchdog(peg_core *core)
{
    uint32_t trips = core->counts.watchdog_trips, lapses = core->counts.session_timeouts;
    if (peg_core_poll(core, now_ns())) {
        if (core->counts.watchdog_trips != trips) {
            fprintf(stderr, "emulator: watchdog: no command for %.1f ms: holding, wrench zeroed\n",
                    (double)(now_ns() - core->last_cmd_ns) / 1e6);
        }
        if (core->counts.session_timeouts != lapses) {
            fprintf(stderr, "emulator: link timed out after %.1f ms of silence: holding, wrench zeroed\n",
                    (double)(now_ns() - core->last_cmd_ns) / 1e6);
        }
    }
}

static const char *const STATE_NAMES[] = {"IDLE", "HOLDING", "MOVING", "READY", "RUNNING", "WATCHDOG_HOLD",
                                          "SAFE_STOPPED", "FAULT"};

int main(int argc, char **argv)
{
    options o;
    sim_robot robot;
    peg_core core;
    peg_sensors sensors;
    const char *bad;
    int sock, urandom, estop_seen = 0, estop = 0;
    struct sockaddr_in addr;
    socklen_t addr_len = sizeof addr;
    uint8_t buf[2048];
    uint8_t reply[PEG_STATE_SIZE];
    uint64_t started, end_ns = 0;
    double start_pose[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    struct sigaction sa;

    parse(argc, argv, &o);
    urandom = open("/dev/urandom", O_RDONLY);
    bad = peg_core_init(&core, &o.cfg, urandom32, &urandom);
    if (bad != NULL) {
        fprintf(stderr, "peg-controller-sim: %s is invalid: outside the controller's compile-time maxima\n", bad);
        return 2;
    }
    robot_open(&robot, o.model, o.substeps, o.max_penetration_um, &o.cell, o.model_wider);
    start_pose[2] = o.height_mm;
    robot_place(&robot, start_pose); /* a defined pose before the first RESET */
    memset(&sensors, 0, sizeof sensors);
    robot_sense(&robot, &sensors);

    sock = socket(AF_INET, SOCK_DGRAM, 0);
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons((uint16_t)o.port);
    if (sock < 0 || inet_pton(AF_INET, o.host, &addr.sin_addr) != 1 ||
        bind(sock, (struct sockaddr *)&addr, sizeof addr) != 0) {
        fprintf(stderr, "peg-controller-sim: cannot listen on %s:%d (%s)\n", o.host, o.port, strerror(errno));
        return 1;
    }
    fcntl(sock, F_SETFL, fcntl(sock, F_GETFL, 0) | O_NONBLOCK);
    getsockname(sock, (struct sockaddr *)&addr, &addr_len);
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_stop;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sa.sa_handler = on_usr1;
    sigaction(SIGUSR1, &sa, NULL);
    printf("peg-controller-sim: listening on %s:%u (period %u us, %d substeps)\n", o.host,
           (unsigned)ntohs(addr.sin_port), o.cfg.period_us, o.substeps);
    fflush(stdout);
    started = now_ns();
    if (o.duration_s > 0) end_ns = started + (uint64_t)(o.duration_s * 1e9);

    while (!stop_requested && (end_ns == 0 || now_ns() < end_ns)) {
        fd_set readable;
        struct timeval tv;
        uint64_t deadline = peg_core_watchdog_deadline(&core), t = now_ns();
        uint64_t wait_ns = 50000000ull;
        unsigned k;
        if (estop_toggles != estop_seen) {
            estop_seen = estop_toggles;
            estop = !estop;
            fprintf(stderr, "emulator: emergency stop %s\n", estop ? "pressed" : "released");
        }
        peg_core_robot_status(&core, estop, 1, 0); /* the robot's status, as a robot reads it each tick */
        robot_set_wrench(&robot, core.reference);
        if (deadline != 0) { /* wake 1 ms early and poll up to the watchdog time */
            uint64_t left = deadline > t + 1000000ull ? deadline - t - 1000000ull : 0;
            if (left < wait_ns) wait_ns = left;
        }
        FD_ZERO(&readable);
        FD_SET(sock, &readable);
        tv.tv_sec = (time_t)(wait_ns / 1000000000ull);
        tv.tv_usec = (suseconds_t)((wait_ns % 1000000000ull) / 1000u);
        if (select(sock + 1, &readable, NULL, NULL, &tv) < 0 && errno != EINTR) break;
        poll_watchdog(&core);
        for (k = 0; k < PEG_RECEIVE_BUDGET; k++) {
            struct sockaddr_in from;
            socklen_t from_len = sizeof from;
            peg_addr src;
            peg_action act;
            uint8_t before = core.state;
            uint64_t last_before = core.last_cmd_ns;
            ssize_t n = recvfrom(sock, buf, sizeof buf, 0, (struct sockaddr *)&from, &from_len);
            if (n < 0) break;
            src.ip = ntohl(from.sin_addr.s_addr);
            src.port = ntohs(from.sin_port);
            act = peg_core_receive(&core, buf, (size_t)n, src, now_ns());
            if (act != PEG_DO_NOTHING) {
                int failed = 0;
                if (act == PEG_DO_RUN) {
                    failed = robot_period(&robot, core.reference);
                } else if (act == PEG_DO_MOVE) {
                    robot_place(&robot, core.start_pose); /* the move is instant here */
                }
                if (act == PEG_DO_MOVE || act == PEG_DO_RUN) {
                    /* once per period: the checks and the reply read the same reading */
                    robot_sense(&robot, &sensors);
                }
                sensors.fault = 0;
                if (act == PEG_DO_MOVE) {
                    double placed[6];
                    robot_placed_pose(&robot, placed);
                    peg_core_move_done(&core, placed); /* READY only at the target */
                } else if (act == PEG_DO_RUN) {
                    if (failed) {
                        peg_core_fault(&core, PEG_FAULT_PLATFORM);
                    }
                    peg_core_period_done(&core, &sensors); /* a fault zeroes the reference */
                    if (core.state == PEG_FAULT) {
                        fprintf(stderr, "emulator: controller fault: %s (penetration %.2f um)\n",
                                peg_fault_name(core.fault), sensors.penetration_um);
                    }
                }
                robot_set_wrench(&robot, core.reference);
                if (core.state == PEG_SAFE_STOPPED && before != PEG_SAFE_STOPPED) {
                    fprintf(stderr, "emulator: SAFE-STOP from the PC (state %s) %.1f ms after the last command: "
                                    "holding, wrench zeroed\n",
                            STATE_NAMES[before], (double)(now_ns() - last_before) / 1e6);
                }
                if (peg_core_reply(&core, &sensors, now_ns(), reply, sizeof reply) == PEG_STATE_SIZE) {
                    struct sockaddr_in to;
                    memset(&to, 0, sizeof to);
                    to.sin_family = AF_INET;
                    to.sin_addr.s_addr = htonl(core.reply_to.ip);
                    to.sin_port = htons(core.reply_to.port);
                    sendto(sock, reply, sizeof reply, 0, (struct sockaddr *)&to, sizeof to);
                }
            }
            poll_watchdog(&core);
        }
    }
    close(sock);
    if (urandom >= 0) close(urandom);
    print_counters(&core, &robot);
    robot_close(&robot);
    return 0;
}
