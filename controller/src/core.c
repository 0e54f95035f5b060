#include "peg/core.h"

#include <math.h>
#include <string.h>

static const double ZERO6[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};

void peg_config_defaults(peg_config *c)
{
    memset(c, 0, sizeof *c);
    c->period_us = 10000u;
    c->watchdog_periods = 3u;
    c->session_timeout_ms = 2000u;
    c->peer_ip = 0x7F000001u; /* 127.0.0.1 */
    c->max_force_n = PEG_GP8_RATED_FORCE_N;
    c->max_torque_nm = 5.0;
    c->max_force_rate_n_per_s = PEG_MAX_FORCE_RATE_N_PER_S;
    c->max_torque_rate_nm_per_s = PEG_MAX_TORQUE_RATE_NM_PER_S;
    c->workspace_xy_mm = PEG_MAX_WORKSPACE_XY_MM;
    c->workspace_z_min_mm = PEG_MIN_WORKSPACE_Z_MM;
    c->workspace_z_max_mm = PEG_MAX_WORKSPACE_Z_MM;
    c->max_tilt_deg = PEG_MAX_TILT_DEG;
    c->max_measured_force_n = PEG_GP8_RATED_FORCE_N;
    c->max_measured_torque_nm = PEG_GP8_RATED_TORQUE_NM;
    c->counts_per_n = 0.0; /* not set: the robot's, measured (docs/controller.md, "Force units") */
    c->counts_per_nm = 0.0;
    c->commissioning = 0;
    c->key_len = 0;
}

static const char *const FAULT_NAMES[PEG_FAULTS] = {
    "none",     "workspace",    "tilt",          "measured_force",    "measured_torque", "sensor",
    "platform", "reference",    "impedance",     "force_scale",       "impedance_setting", "tool_frame",
    "force_disagrees", "off_target", "servo_off", "alarm",            "move"};

const char *peg_fault_name(unsigned fault)
{
    return fault < (unsigned)PEG_FAULTS ? FAULT_NAMES[fault] : "?";
}

static int scale_valid(double v)
{
    return v == 0.0 || (isfinite(v) && v >= PEG_MIN_COUNTS && v <= PEG_MAX_COUNTS);
}

static int within(double v, double lo, double hi)
{
    return isfinite(v) && v >= lo && v <= hi;
}

static int positive_within(double v, double hi)
{
    return isfinite(v) && v > 0.0 && v <= hi;
}

const char *const peg_config_fields[PEG_CONFIG_FIELDS] = {
    "max_force_n",     "max_torque_nm",     "max_force_rate_n_per_s", "max_torque_rate_nm_per_s",
    "workspace_xy_mm", "max_tilt_deg",      "workspace_z_min_mm",     "workspace_z_max_mm",
    "max_measured_force_n", "max_measured_torque_nm"};

unsigned peg_config_field_index(const char *name)
{
    unsigned i;
    if (name == NULL) return 0;
    for (i = 0; i < PEG_CONFIG_FIELDS; i++) {
        if (strcmp(name, peg_config_fields[i]) == 0) return i + 1u;
    }
    return 0;
}

const char *peg_config_check(const peg_config *c)
{
    if (c == NULL) {
        return "config";
    }
    if (c->period_us < PEG_MIN_PERIOD_US || c->period_us > PEG_MAX_PERIOD_US) {
        return "period_us";
    }
    if (c->watchdog_periods < 1u || c->watchdog_periods > PEG_MAX_WATCHDOG_PERIODS) {
        return "watchdog_periods";
    }
    /* a session lapses no sooner than the watchdog holds: a silent owner is stopped first */
    if (c->session_timeout_ms < 1u ||
        (uint64_t)c->session_timeout_ms * 1000u < (uint64_t)c->watchdog_periods * c->period_us) {
        return "session_timeout_ms";
    }
    /* the CONFIGURE settings, in the order of peg_config_fields (the first bad one is named) */
    if (!positive_within(c->max_force_n, PEG_GP8_RATED_FORCE_N)) {
        return "max_force_n";
    }
    if (!positive_within(c->max_torque_nm, PEG_GP8_RATED_TORQUE_NM)) {
        return "max_torque_nm";
    }
    if (!positive_within(c->max_force_rate_n_per_s, PEG_MAX_FORCE_RATE_N_PER_S)) {
        return "max_force_rate_n_per_s";
    }
    if (!positive_within(c->max_torque_rate_nm_per_s, PEG_MAX_TORQUE_RATE_NM_PER_S)) {
        return "max_torque_rate_nm_per_s";
    }
    if (!positive_within(c->workspace_xy_mm, PEG_MAX_WORKSPACE_XY_MM)) {
        return "workspace_xy_mm";
    }
    if (!positive_within(c->max_tilt_deg, PEG_MAX_TILT_DEG)) {
        return "max_tilt_deg";
    }
    if (!within(c->workspace_z_min_mm, PEG_MIN_WORKSPACE_Z_MM, PEG_MAX_WORKSPACE_Z_MM)) {
        return "workspace_z_min_mm";
    }
    if (!within(c->workspace_z_max_mm, c->workspace_z_min_mm, PEG_MAX_WORKSPACE_Z_MM) ||
        !(c->workspace_z_max_mm > c->workspace_z_min_mm)) {
        return "workspace_z_max_mm";
    }
    if (!positive_within(c->max_measured_force_n, PEG_GP8_RATED_FORCE_N)) {
        return "max_measured_force_n";
    }
    if (!positive_within(c->max_measured_torque_nm, PEG_GP8_RATED_TORQUE_NM)) {
        return "max_measured_torque_nm";
    }
    if (!scale_valid(c->counts_per_n)) {
        return "counts_per_n";
    }
    if (!scale_valid(c->counts_per_nm)) {
        return "counts_per_nm";
    }
    if (c->commissioning > 1u) {
        return "commissioning";
    }
    if (c->key_len != 0u && (c->key_len < PEG_KEY_MIN || c->key_len > PEG_KEY_MAX)) {
        return "key_len";
    }
    return NULL;
}

const char *peg_core_init(peg_core *core, const peg_config *cfg, uint32_t (*random32)(void *ctx),
                          void *random_ctx)
{
    const char *bad = peg_config_check(cfg);
    memset(core, 0, sizeof *core);
    core->state = PEG_IDLE;
    core->random32 = random32;
    core->random_ctx = random_ctx;
    if (bad != NULL || random32 == NULL) {
        return bad != NULL ? bad : "random32";
    }
    core->cfg = *cfg;
    return NULL;
}

static int latched(uint8_t state)
{
    return state == PEG_WATCHDOG_HOLD || state == PEG_SAFE_STOPPED || state == PEG_FAULT;
}

static uint64_t watchdog_ns(const peg_core *core)
{
    return (uint64_t)core->cfg.watchdog_periods * (uint64_t)core->cfg.period_us * 1000u;
}

static void hold(peg_core *core)
{
    memcpy(core->reference, ZERO6, sizeof core->reference);
}

static void hold_unless_latched(peg_core *core, uint8_t state)
{
    hold(core);
    if (!latched(core->state)) {
        core->state = state;
    }
}

const char *peg_core_outside_box(const peg_config *c, const double pose[6])
{
    unsigned i;
    for (i = 0; i < 6; i++) {
        if (!isfinite(pose[i])) {
            return "not finite";
        }
    }
    if (fabs(pose[0]) > c->workspace_xy_mm || fabs(pose[1]) > c->workspace_xy_mm) {
        return "x, y outside workspace_xy_mm";
    }
    if (pose[2] < c->workspace_z_min_mm || pose[2] > c->workspace_z_max_mm) {
        return "z outside [workspace_z_min_mm, workspace_z_max_mm]";
    }
    return NULL;
}

/* Why a RESET target is refused: outside the box, or its orientation too far from the taught
 * nominal (roll, pitch beyond max_tilt_deg; yaw beyond PEG_MAX_START_YAW_DEG). */
static const char *target_refused(const peg_config *c, const double pose[6])
{
    const char *outside = peg_core_outside_box(c, pose);
    if (outside != NULL) {
        return outside;
    }
    if (fabs(pose[3]) > c->max_tilt_deg || fabs(pose[4]) > c->max_tilt_deg) {
        return "roll, pitch outside max_tilt_deg";
    }
    if (fabs(pose[5]) > PEG_MAX_START_YAW_DEG) {
        return "yaw outside PEG_MAX_START_YAW_DEG";
    }
    return NULL;
}

/* A linked session is its owner's until the owner has been silent for the session timeout,
 * whatever the state (a safe-stopped or held session included). */
static int session_live(const peg_core *core, uint64_t now_ns)
{
    return core->linked && core->has_last_cmd &&
           now_ns - core->last_cmd_ns < (uint64_t)core->cfg.session_timeout_ms * 1000000u;
}

static void fault(peg_core *core, peg_fault why)
{
    hold(core);
    if (core->state != PEG_FAULT) {
        core->fault = (uint8_t)why;
        core->counts.faults++;
    }
    core->state = PEG_FAULT;
    core->settled_periods = 0;
}

void peg_core_fault(peg_core *core, peg_fault why)
{
    fault(core, why);
}

int peg_core_force_control(const peg_core *core)
{
    return core->state == PEG_READY || core->state == PEG_RUNNING;
}

static int same_addr(peg_addr a, peg_addr b)
{
    return a.ip == b.ip && a.port == b.port;
}

/* Scale v[0..3) down to norm lim (direction kept); 1 when it was above. */
static int clamp_norm(double *v, double lim)
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    unsigned i;
    if (!(n > lim)) {
        return 0;
    }
    for (i = 0; i < 3; i++) {
        v[i] = v[i] * (lim / n);
        if (fabs(v[i]) > lim) v[i] = v[i] < 0.0 ? -lim : lim; /* rounding */
    }
    return 1;
}

/* Clamp the force and torque norms to the limits, then limit the change per period (a
 * component towards zero, zero itself included, is never limited), then clamp again. */
static void limit_wrench(peg_core *core, const double target[6])
{
    const peg_config *c = &core->cfg;
    double period_s = (double)c->period_us * 1e-6;
    double fmax = c->max_force_n, tmax = c->max_torque_nm, w[6];
    unsigned i;
    int clamped = 0, rated = 0;
    if (c->commissioning) {
        fmax = fmax < PEG_COMMISSIONING_MAX_FORCE_N ? fmax : PEG_COMMISSIONING_MAX_FORCE_N;
        tmax = tmax < PEG_COMMISSIONING_MAX_TORQUE_NM ? tmax : PEG_COMMISSIONING_MAX_TORQUE_NM;
    }
    memcpy(w, target, sizeof w);
    clamped |= clamp_norm(w, fmax);
    clamped |= clamp_norm(w + 3, tmax);
    for (i = 0; i < 6; i++) {
        double step = ((i < 3) ? c->max_force_rate_n_per_s : c->max_torque_rate_nm_per_s) * period_s;
        double prev = core->reference[i];
        int towards_zero = w[i] == 0.0 || (fabs(w[i]) <= fabs(prev) && (w[i] > 0.0) == (prev > 0.0));
        if (!towards_zero) { /* away from zero or across it */
            if (w[i] > prev + step) {
                w[i] = prev + step;
                rated = 1;
            } else if (w[i] < prev - step) {
                w[i] = prev - step;
                rated = 1;
            }
        }
    }
    clamped |= clamp_norm(w, fmax); /* a rate-limited component kept away from zero */
    clamped |= clamp_norm(w + 3, tmax);
    memcpy(core->reference, w, sizeof w);
    core->limit_hit = (uint8_t)(clamped || rated);
    if (clamped) {
        core->counts.limit_hit++;
    }
    if (rated) {
        core->counts.rate_limited++;
    }
}

static peg_action apply(peg_core *core, const peg_command *cmd)
{
    peg_counters *n = &core->counts;
    n->modes[cmd->mode]++;
    if ((core->estop || core->servo_off || core->alarm) &&
        (cmd->mode == PEG_MODE_RESET || cmd->mode == PEG_MODE_RUN)) {
        n->refused_estop++;
        return PEG_DO_REPLY;
    }
    switch (cmd->mode) {
    case PEG_MODE_RESET:
        if (core->cfg.counts_per_n == 0.0 || core->cfg.counts_per_nm == 0.0) {
            if (!core->cfg.commissioning) { /* no scale: the force applied would be a guess */
                n->reset_refused++;
                fault(core, PEG_FAULT_FORCE_SCALE);
                return PEG_DO_REPLY;
            }
        }
        if (target_refused(&core->cfg, cmd->start_pose) != NULL) {
            n->reset_refused++; /* never moves there: holds, LIMIT_HIT in the reply */
            core->limit_hit = 1;
            hold_unless_latched(core, PEG_HOLDING);
            return PEG_DO_REPLY;
        }
        if ((core->state == PEG_MOVING || core->state == PEG_READY) &&
            memcmp(core->start_pose, cmd->start_pose, sizeof core->start_pose) == 0) {
            return PEG_DO_REPLY; /* the PC resends RESET until READY: the same move goes on */
        }
        hold(core); /* a new target: the platform drops any move under way and starts this one */
        memcpy(core->start_pose, cmd->start_pose, sizeof core->start_pose);
        core->steps = 0;
        core->limit_hit = 0;
        core->fault = PEG_FAULT_NONE;
        core->settled_periods = 0;
        core->state = PEG_MOVING;
        return PEG_DO_MOVE;
    case PEG_MODE_RUN:
        if (core->state != PEG_READY && core->state != PEG_RUNNING) {
            n->run_refused++;
            return PEG_DO_REPLY;
        }
        limit_wrench(core, cmd->wrench);
        core->state = PEG_RUNNING;
        core->steps++;
        return PEG_DO_RUN;
    case PEG_MODE_HOLD:
        hold_unless_latched(core, PEG_HOLDING);
        return PEG_DO_REPLY;
    case PEG_MODE_SAFE_STOP:
        hold(core);
        core->state = PEG_SAFE_STOPPED;
        return PEG_DO_REPLY;
    case PEG_MODE_STOP_LINK:
        hold_unless_latched(core, PEG_IDLE);
        core->linked = 0;
        return PEG_DO_REPLY;
    default:
        return PEG_DO_REPLY;
    }
}

static peg_action answer(peg_core *core, const peg_command *cmd, peg_addr to, uint32_t extra, peg_action act)
{
    core->pending = *cmd;
    core->reply_to = to;
    core->reply_extra = extra;
    core->reply_detail = 0;
    return act;
}

/* Apply a CONFIGURE's limits (0), or refuse them: the 1-based index of the first bad
 * setting, nothing changed. */
static unsigned configure(peg_core *core, const peg_command *cmd)
{
    peg_config next = core->cfg;
    const char *bad;
    unsigned i;
    core->counts.configure++;
    core->counts.modes[PEG_MODE_CONFIGURE]++;
    next.max_force_n = cmd->wrench[0];
    next.max_torque_nm = cmd->wrench[1];
    next.max_force_rate_n_per_s = cmd->wrench[2];
    next.max_torque_rate_nm_per_s = cmd->wrench[3];
    next.workspace_xy_mm = cmd->wrench[4];
    next.max_tilt_deg = cmd->wrench[5];
    next.workspace_z_min_mm = cmd->start_pose[0];
    next.workspace_z_max_mm = cmd->start_pose[1];
    next.max_measured_force_n = cmd->start_pose[2];
    next.max_measured_torque_nm = cmd->start_pose[3];
    bad = peg_config_check(&next);
    if (bad != NULL || cmd->start_pose[4] != 0.0 || cmd->start_pose[5] != 0.0) {
        unsigned index = peg_config_field_index(bad);
        core->counts.config_refused++;
        return index != 0u ? index : PEG_CONFIG_FIELDS; /* unused slots set: the last index */
    }
    core->cfg = next;
    for (i = 0; i < 6; i++) { /* lower limits act at once: the present reference towards zero */
        double lim = (i < 3) ? next.max_force_n : next.max_torque_nm;
        if (core->reference[i] > lim) core->reference[i] = lim;
        if (core->reference[i] < -lim) core->reference[i] = -lim;
    }
    return 0;
}

/* A SAFE_STOP: honoured from any sender of the PC address, linked or not, with any sequence
 * number, tagged or not (stopping is always allowed). It moves the sequence state only when
 * it is the owner's, authentic and newer: an untagged or replayed stop never makes the
 * owner's next command look old. */
static peg_action safe_stop(peg_core *core, const peg_command *cmd, peg_addr from, int authentic, uint64_t now_ns)
{
    peg_counters *n = &core->counts;
    peg_action act;
    if (!core->linked) {
        n->stops_unlinked++;
    } else if (!same_addr(from, core->peer)) {
        n->foreign_safe_stop++;
    } else if (authentic && peg_seq_newer(cmd->seq, core->last_cmd_seq)) {
        core->last_cmd_seq = cmd->seq;
        core->last_cmd_ns = now_ns;
        core->has_last_cmd = 1;
    } else {
        n->stops_untracked++;
    }
    act = apply(core, cmd);
    return answer(core, cmd, from, 0u, act);
}

peg_action peg_core_receive(peg_core *core, const uint8_t *data, size_t len, peg_addr from, uint64_t now_ns)
{
    peg_counters *n = &core->counts;
    peg_command cmd;
    peg_decode_result r;
    peg_action act;
    int authentic, owner, live;
    n->received++;
    if (core->cfg.peer_ip != 0u && from.ip != core->cfg.peer_ip) {
        n->foreign++;
        return PEG_DO_NOTHING;
    }
    r = peg_decode_command(data, len, &cmd);
    if (r != PEG_DECODE_OK) {
        if (core->linked && !same_addr(from, core->peer)) {
            n->foreign++;
        } else {
            n->malformed[r]++;
        }
        return PEG_DO_NOTHING;
    }
    authentic = core->cfg.key_len == 0u ||
                peg_tag_valid(core->cfg.key, core->cfg.key_len,
                              cmd.mode == PEG_MODE_START_LINK ? 0u : core->session, data, len);
    if (cmd.mode == PEG_MODE_SAFE_STOP) {
        return safe_stop(core, &cmd, from, authentic, now_ns);
    }
    if (!authentic) {
        n->auth_failed++; /* missing or wrong tag: not the key's holder, or a replay */
        if (cmd.mode == PEG_MODE_START_LINK) {
            return answer(core, &cmd, from, PEG_STATUS_REFUSED | PEG_STATUS_AUTH_FAILED, PEG_DO_REPLY);
        }
        return PEG_DO_NOTHING;
    }
    live = session_live(core, now_ns);
    owner = core->linked && same_addr(from, core->peer);
    if (core->linked && !owner) {
        if (cmd.mode != PEG_MODE_START_LINK) {
            n->foreign++; /* a live session's commands come from its owner only */
            return PEG_DO_NOTHING;
        }
        if (live) { /* the owner's until it has been silent for the session timeout */
            n->start_link_refused++;
            return answer(core, &cmd, from, PEG_STATUS_REFUSED, PEG_DO_REPLY);
        }
    }
    if (!core->linked && cmd.mode != PEG_MODE_START_LINK) {
        n->not_linked++;
        return PEG_DO_NOTHING;
    }
    if (owner && live && !peg_seq_newer(cmd.seq, core->last_cmd_seq)) {
        n->old_seq++; /* duplicate, reordered, delayed or replayed (a START_LINK too) */
        return PEG_DO_NOTHING;
    }
    core->last_cmd_seq = cmd.seq;
    core->last_cmd_ns = now_ns;
    core->has_last_cmd = 1;
    if (cmd.mode == PEG_MODE_START_LINK) {
        uint32_t session = core->random32(core->random_ctx);
        core->peer = from;
        core->linked = 1;
        core->session = session != 0u ? session : 1u; /* 0 is the tag's session of START_LINK */
        hold_unless_latched(core, PEG_HOLDING);
        n->start_link++;
        n->modes[cmd.mode]++;
        act = PEG_DO_REPLY;
    } else if (cmd.mode == PEG_MODE_CONFIGURE) {
        unsigned bad = configure(core, &cmd);
        act = answer(core, &cmd, from, bad ? PEG_STATUS_CONFIG_REFUSED : 0u, PEG_DO_REPLY);
        core->reply_detail = (uint8_t)bad;
        return act;
    } else {
        act = apply(core, &cmd);
    }
    return answer(core, &cmd, from, 0u, act);
}

uint64_t peg_core_watchdog_deadline(const peg_core *core)
{
    if (core->state != PEG_RUNNING || !core->has_last_cmd) {
        return 0;
    }
    return core->last_cmd_ns + watchdog_ns(core);
}

int peg_core_poll(peg_core *core, uint64_t now_ns)
{
    int tripped = 0;
    if (!core->has_last_cmd) {
        return 0;
    }
    if (core->state == PEG_RUNNING && now_ns - core->last_cmd_ns >= watchdog_ns(core)) {
        core->state = PEG_WATCHDOG_HOLD;
        hold(core);
        core->counts.watchdog_trips++;
        tripped = 1;
    }
    if (core->linked && now_ns - core->last_cmd_ns >= (uint64_t)core->cfg.session_timeout_ms * 1000000u) {
        core->linked = 0;
        core->counts.session_timeouts++;
        hold_unless_latched(core, PEG_IDLE); /* a forgotten PC's wrench never stays applied */
        tripped = 1;
    }
    return tripped;
}

void peg_core_move_done(peg_core *core, const double pose[6])
{
    unsigned i;
    if (core->state != PEG_MOVING) {
        return;
    }
    for (i = 0; i < 6; i++) {
        double tol = i < 3 ? PEG_AT_START_MM : PEG_AT_START_DEG;
        if (!isfinite(pose[i]) || !(fabs(pose[i] - core->start_pose[i]) <= tol)) {
            fault(core, PEG_FAULT_OFF_TARGET); /* the move ended elsewhere: never READY there */
            return;
        }
    }
    core->state = PEG_READY;
    core->last_z_mm = pose[2];
    core->settled_periods = 0;
}

void peg_core_robot_status(peg_core *core, int estop, int servo_on, int alarm)
{
    int active = core->state == PEG_MOVING || peg_core_force_control(core);
    core->estop = (uint8_t)(estop != 0);
    core->servo_off = (uint8_t)(servo_on == 0);
    core->alarm = (uint8_t)(alarm != 0);
    if (core->estop) {
        hold(core); /* the robot stops; the reference must not wait for it */
        if (active) {
            core->state = PEG_SAFE_STOPPED;
        }
    }
    if (core->servo_off || core->alarm) {
        hold(core);
        if (active) {
            fault(core, core->alarm ? PEG_FAULT_ALARM : PEG_FAULT_SERVO_OFF);
        }
    }
}

static double norm3(const double *v)
{
    return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

/* The force-scale check: settled under a steady reference, the measured Fz balances it. */
static int force_disagrees(peg_core *core, const peg_sensors *s)
{
    const double period_s = (double)core->cfg.period_us * 1e-6;
    double ref = core->reference[2];
    double vz = (s->pose[2] - core->last_z_mm) / period_s;
    double ratio;
    core->last_z_mm = s->pose[2];
    if (core->state != PEG_RUNNING || fabs(ref) < PEG_AGREE_MIN_N || fabs(vz) > PEG_SETTLED_MM_PER_S ||
        fabs(ref - core->agree_ref) > 0.1 * fabs(core->agree_ref)) {
        core->settled_periods = 0;
        core->agree_ref = ref;
        return 0;
    }
    if (++core->settled_periods < PEG_AGREE_PERIODS) {
        return 0;
    }
    ratio = -s->wrench[2] / ref;
    return !(ratio >= 1.0 / PEG_AGREE_RATIO && ratio <= PEG_AGREE_RATIO);
}

void peg_core_period_done(peg_core *core, const peg_sensors *s)
{
    const peg_config *c = &core->cfg;
    peg_fault why = PEG_FAULT_NONE;
    unsigned i;
    if (!peg_core_force_control(core)) {
        return;
    }
    for (i = 0; i < 6; i++) {
        if (!isfinite(s->pose[i]) || !isfinite(s->wrench[i])) {
            why = PEG_FAULT_SENSOR;
        }
    }
    if (s->fault) {
        why = PEG_FAULT_SENSOR;
    } else if (why == PEG_FAULT_NONE && peg_core_outside_box(c, s->pose) != NULL) {
        why = PEG_FAULT_WORKSPACE;
    } else if (why == PEG_FAULT_NONE && (fabs(s->pose[3] - core->start_pose[3]) > c->max_tilt_deg ||
                                         fabs(s->pose[4] - core->start_pose[4]) > c->max_tilt_deg)) {
        why = PEG_FAULT_TILT;
    } else if (why == PEG_FAULT_NONE && !(norm3(s->wrench) <= c->max_measured_force_n)) {
        why = PEG_FAULT_MEASURED_FORCE;
    } else if (why == PEG_FAULT_NONE && !(norm3(s->wrench + 3) <= c->max_measured_torque_nm)) {
        why = PEG_FAULT_MEASURED_TORQUE;
    } else if (why == PEG_FAULT_NONE && force_disagrees(core, s)) {
        why = PEG_FAULT_FORCE_DISAGREES;
    }
    if (why != PEG_FAULT_NONE) {
        fault(core, why);
    }
}

static uint32_t status_of(const peg_core *core)
{
    uint32_t s = core->estop ? PEG_STATUS_ESTOP : 0u;
    if (core->servo_off) {
        s |= PEG_STATUS_SERVO_OFF;
    }
    if (core->alarm) {
        s |= PEG_STATUS_ALARM;
    }
    if (core->cfg.commissioning) {
        s |= PEG_STATUS_COMMISSIONING;
    }
    if (core->sensor_fault) {
        s |= PEG_STATUS_SENSOR_FAULT;
    }
    if (core->cfg.key_len != 0u) {
        s |= PEG_STATUS_AUTH_REQUIRED;
    }
    if (core->limit_hit) {
        s |= PEG_STATUS_LIMIT_HIT;
    }
    switch (core->state) {
    case PEG_FAULT:
        s |= PEG_STATUS_FAULT;
        break;
    case PEG_WATCHDOG_HOLD:
        s |= PEG_STATUS_WATCHDOG;
        break;
    case PEG_READY:
        s |= PEG_STATUS_AT_START;
        break;
    case PEG_SAFE_STOPPED:
        s |= PEG_STATUS_SAFE_STOPPED;
        break;
    default:
        break;
    }
    return s;
}

size_t peg_core_reply(peg_core *core, const peg_sensors *s, uint64_t now_ns, uint8_t *out, size_t cap)
{
    peg_state st;
    unsigned i;
    int valid = !s->fault;
    memset(&st, 0, sizeof st);
    for (i = 0; i < 6; i++) {
        valid = valid && isfinite(s->pose[i]) && isfinite(s->wrench[i]);
        st.applied_wrench[i] = core->reference[i];
    }
    valid = valid && isfinite(s->penetration_um);
    if (valid) {
        for (i = 0; i < 6; i++) {
            st.pose[i] = s->pose[i];
            st.wrench[i] = s->wrench[i];
        }
        st.penetration_um = s->penetration_um;
    } else { /* a failed measurement: zeros flagged SENSOR_FAULT and a fault, never a number */
        fault(core, PEG_FAULT_SENSOR);
        for (i = 0; i < 6; i++) {
            st.applied_wrench[i] = 0.0;
        }
    }
    core->sensor_fault = (uint8_t)!valid;
    core->reply_seq = peg_next_seq(core->reply_seq);
    st.seq = core->reply_seq;
    st.echo_seq = core->pending.seq;
    st.t_send_ns = now_ns;
    st.t_echo_ns = core->pending.t_send_ns;
    st.state = core->state;
    st.status = status_of(core) | core->reply_extra;
    st.detail = core->reply_detail != 0u ? core->reply_detail
                                         : (core->state == PEG_FAULT ? core->fault : (uint8_t)0u);
    st.period_us = core->cfg.period_us;
    st.session = core->session;
    st.time_ns = core->steps * (uint64_t)core->cfg.period_us * 1000u;
    if (peg_encode_state(&st, out, cap) == 0u) {
        return 0;
    }
    core->counts.replies++;
    return PEG_STATE_SIZE;
}
