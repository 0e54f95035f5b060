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
    c->key_len = 0;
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
    if (c->session_timeout_ms < 1u) {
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

static int session_live(const peg_core *core, uint64_t now_ns)
{
    return core->has_last_cmd && now_ns - core->last_cmd_ns < watchdog_ns(core);
}

static int same_addr(peg_addr a, peg_addr b)
{
    return a.ip == b.ip && a.port == b.port;
}

/* Clamp to the limits, then limit the change per period (towards zero always allowed). */
static void limit_wrench(peg_core *core, const double target[6])
{
    const peg_config *c = &core->cfg;
    double period_s = (double)c->period_us * 1e-6;
    unsigned i;
    int clamped = 0, rated = 0;
    for (i = 0; i < 6; i++) {
        double lim = (i < 3) ? c->max_force_n : c->max_torque_nm;
        double step = ((i < 3) ? c->max_force_rate_n_per_s : c->max_torque_rate_nm_per_s) * period_s;
        double prev = core->reference[i];
        double w = target[i];
        if (w > lim) {
            w = lim;
            clamped = 1;
        } else if (w < -lim) {
            w = -lim;
            clamped = 1;
        }
        if (fabs(w) > fabs(prev) || (w > 0.0) != (prev > 0.0)) { /* away from zero or across it */
            if (w > prev + step) {
                w = prev + step;
                rated = 1;
            } else if (w < prev - step) {
                w = prev - step;
                rated = 1;
            }
        }
        core->reference[i] = w;
    }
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
    if (core->estop && (cmd->mode == PEG_MODE_RESET || cmd->mode == PEG_MODE_RUN)) {
        n->refused_estop++;
        return PEG_DO_REPLY;
    }
    switch (cmd->mode) {
    case PEG_MODE_RESET:
        if (peg_core_outside_box(&core->cfg, cmd->start_pose) != NULL) {
            n->reset_refused++; /* never moves there: holds, LIMIT_HIT in the reply */
            core->limit_hit = 1;
            hold_unless_latched(core, PEG_HOLDING);
            return PEG_DO_REPLY;
        }
        if ((core->state == PEG_MOVING || core->state == PEG_READY) &&
            memcmp(core->start_pose, cmd->start_pose, sizeof core->start_pose) == 0) {
            return PEG_DO_REPLY; /* the PC resends RESET until READY: the same move goes on */
        }
        hold(core);
        memcpy(core->start_pose, cmd->start_pose, sizeof core->start_pose);
        core->steps = 0;
        core->limit_hit = 0;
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

peg_action peg_core_receive(peg_core *core, const uint8_t *data, size_t len, peg_addr from, uint64_t now_ns)
{
    peg_counters *n = &core->counts;
    peg_command cmd;
    peg_decode_result r;
    peg_action act;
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
    if (core->cfg.key_len != 0u && cmd.mode != PEG_MODE_SAFE_STOP &&
        !peg_tag_valid(core->cfg.key, core->cfg.key_len, cmd.mode == PEG_MODE_START_LINK ? 0u : core->session,
                       data, len)) {
        n->auth_failed++; /* missing or wrong tag: not the key's holder, or a replay */
        if (cmd.mode == PEG_MODE_START_LINK) {
            return answer(core, &cmd, from, PEG_STATUS_REFUSED | PEG_STATUS_AUTH_FAILED, PEG_DO_REPLY);
        }
        return PEG_DO_NOTHING;
    }
    if (core->linked && !same_addr(from, core->peer)) {
        if (cmd.mode == PEG_MODE_SAFE_STOP) { /* stopping is always allowed, from any sender */
            n->foreign_safe_stop++;
            act = apply(core, &cmd);
            return answer(core, &cmd, from, 0u, act);
        }
        if (cmd.mode != PEG_MODE_START_LINK) {
            n->foreign++; /* a live session's commands come from its owner only */
            return PEG_DO_NOTHING;
        }
        if (session_live(core, now_ns)) {
            n->start_link_refused++;
            return answer(core, &cmd, from, PEG_STATUS_REFUSED, PEG_DO_REPLY);
        }
    }
    if (cmd.mode == PEG_MODE_START_LINK) {
        uint32_t session = core->random32(core->random_ctx);
        core->peer = from;
        core->linked = 1;
        core->session = session != 0u ? session : 1u; /* 0 is the tag's session of START_LINK */
        core->last_cmd_seq = cmd.seq;
        hold_unless_latched(core, PEG_HOLDING);
        n->start_link++;
        n->modes[cmd.mode]++;
        act = PEG_DO_REPLY;
    } else if (!core->linked) {
        n->not_linked++;
        return PEG_DO_NOTHING;
    } else if (!peg_seq_newer(cmd.seq, core->last_cmd_seq)) {
        n->old_seq++; /* duplicate, reordered or delayed */
        return PEG_DO_NOTHING;
    } else if (cmd.mode == PEG_MODE_CONFIGURE) {
        unsigned bad;
        core->last_cmd_seq = cmd.seq;
        core->last_cmd_ns = now_ns;
        core->has_last_cmd = 1;
        bad = configure(core, &cmd);
        act = answer(core, &cmd, from, bad ? PEG_STATUS_CONFIG_REFUSED : 0u, PEG_DO_REPLY);
        core->reply_detail = (uint8_t)bad;
        return act;
    } else {
        core->last_cmd_seq = cmd.seq;
        act = apply(core, &cmd);
    }
    core->last_cmd_ns = now_ns;
    core->has_last_cmd = 1;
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
        if (!latched(core->state)) {
            core->state = PEG_IDLE;
        }
    }
    return tripped;
}

void peg_core_move_done(peg_core *core)
{
    if (core->state == PEG_MOVING) {
        core->state = PEG_READY;
    }
}

static double norm3(const double *v)
{
    return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

void peg_core_period_done(peg_core *core, const peg_sensors *s)
{
    const peg_config *c = &core->cfg;
    int fault = s->fault;
    if (core->state != PEG_RUNNING) {
        return;
    }
    if (!fault && peg_core_outside_box(c, s->pose) != NULL) {
        fault = 1;
    }
    if (!fault && (fabs(s->pose[3] - core->start_pose[3]) > c->max_tilt_deg ||
                   fabs(s->pose[4] - core->start_pose[4]) > c->max_tilt_deg)) {
        fault = 1;
    }
    if (!fault && (!(norm3(s->wrench) <= c->max_measured_force_n) ||
                   !(norm3(s->wrench + 3) <= c->max_measured_torque_nm))) {
        fault = 1;
    }
    if (fault) {
        core->state = PEG_FAULT;
        hold(core);
        core->counts.faults++;
    }
}

static uint32_t status_of(const peg_core *core)
{
    uint32_t s = core->estop ? PEG_STATUS_ESTOP : 0u;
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
    int finite = 1;
    memset(&st, 0, sizeof st);
    for (i = 0; i < 6; i++) {
        st.pose[i] = s->pose[i];
        st.wrench[i] = s->wrench[i];
        st.applied_wrench[i] = core->reference[i];
    }
    st.penetration_um = s->penetration_um;
    for (i = 0; i < 6; i++) {
        if (!isfinite(st.pose[i]) || !isfinite(st.wrench[i])) {
            finite = 0;
            st.pose[i] = isfinite(st.pose[i]) ? st.pose[i] : 0.0;
            st.wrench[i] = isfinite(st.wrench[i]) ? st.wrench[i] : 0.0;
        }
    }
    if (!isfinite(st.penetration_um)) {
        finite = 0;
        st.penetration_um = 0.0;
    }
    if (!finite) { /* a failed measurement: report a fault, never a non-finite number */
        core->state = PEG_FAULT;
        hold(core);
        core->counts.faults++;
    }
    core->reply_seq = peg_next_seq(core->reply_seq);
    st.seq = core->reply_seq;
    st.echo_seq = core->pending.seq;
    st.t_send_ns = now_ns;
    st.t_echo_ns = core->pending.t_send_ns;
    st.state = core->state;
    st.status = status_of(core) | core->reply_extra;
    st.detail = core->reply_detail;
    st.period_us = core->cfg.period_us;
    st.session = core->session;
    st.time_ns = core->steps * (uint64_t)core->cfg.period_us * 1000u;
    if (peg_encode_state(&st, out, cap) == 0u) {
        return 0;
    }
    core->counts.replies++;
    return PEG_STATE_SIZE;
}
