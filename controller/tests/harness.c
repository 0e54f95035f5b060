/* A C entry point for the Python property tests (tests/test_safety_properties.py): runs the
 * core through START_LINK, RESET and n RUN commands, 10 ms apart, with the given limits and
 * requested wrenches, and reports the reference wrench after each RUN and its LIMIT_HIT flag.
 * Built as a shared library (make harness), loaded with ctypes. */
#include <string.h>

#include "peg/core.h"

int peg_harness_run(const double limits[4], const double *requests, int n, double *references, int *limit_hits);

static uint32_t fixed_session(void *ctx)
{
    (void)ctx;
    return 12345u;
}

static peg_action send(peg_core *c, uint32_t seq, uint8_t mode, const double *wrench, uint64_t now)
{
    static const double start[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0};
    peg_command cmd;
    uint8_t p[PEG_COMMAND_SIZE];
    peg_addr pc = {0x7F000001u, 40000u};
    size_t len;
    peg_action act;
    memset(&cmd, 0, sizeof cmd);
    cmd.seq = seq;
    cmd.mode = mode;
    if (wrench != NULL) memcpy(cmd.wrench, wrench, sizeof cmd.wrench);
    if (mode == PEG_MODE_RESET) memcpy(cmd.start_pose, start, sizeof start);
    len = peg_encode_command(&cmd, NULL, 0, 0, p, sizeof p);
    act = peg_core_receive(c, p, len, pc, now);
    if (act == PEG_DO_MOVE) peg_core_move_done(c, c->start_pose);
    return act;
}

/* limits: max_force_n, max_torque_nm, max_force_rate_n_per_s, max_torque_rate_nm_per_s.
 * Returns 0, or -1 when the limits are refused by peg_config_check. */
int peg_harness_run(const double limits[4], const double *requests, int n, double *references, int *limit_hits)
{
    peg_core core;
    peg_config cfg;
    uint64_t now = 1000000000ull;
    int k;
    peg_config_defaults(&cfg);
    cfg.counts_per_n = 100.0; /* a scale set: force control starts */
    cfg.counts_per_nm = 1000.0;
    cfg.max_force_n = limits[0];
    cfg.max_torque_nm = limits[1];
    cfg.max_force_rate_n_per_s = limits[2];
    cfg.max_torque_rate_nm_per_s = limits[3];
    if (peg_core_init(&core, &cfg, fixed_session, NULL) != NULL) return -1;
    send(&core, 1, PEG_MODE_START_LINK, NULL, now);
    send(&core, 2, PEG_MODE_RESET, NULL, now);
    for (k = 0; k < n; k++) {
        now += 10000000ull;
        if (send(&core, (uint32_t)(3 + k), PEG_MODE_RUN, requests + 6 * k, now) != PEG_DO_RUN) return -2;
        memcpy(references + 6 * k, core.reference, 6 * sizeof(double));
        limit_hits[k] = core.limit_hit;
    }
    return 0;
}
