#define _POSIX_C_SOURCE 200809L

#include "sim_cell.h"

#include "peg/units.h"

#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const double PI = 3.14159265358979323846;
/* stream 0: uniforms 0..15 (cell.py's per-parameter draws, unused without randomisation),
 * 30 clearance, 31 friction; normals 16..28 (uniforms 32..57): bias (6), compensation, hole (6).
 * Stream 1 + period: normals 0..11 noise and drift increments; uniform 24 a late command. */
enum { U_CLEARANCE = 30, U_FRICTION = 31, N_EPISODE = 16, U_LATE = 24 };

static const char *const FIELDS[5] = {"geom_pos", "geom_size", "geom_aabb", "geom_rbound", "bvh_aabb"};

uint64_t cell_splitmix64(uint64_t x)
{
    uint64_t z = x + 0x9E3779B97F4A7C15ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

double cell_uniform(uint64_t key, uint64_t stream, unsigned index)
{
    uint64_t bits = cell_splitmix64(key ^ cell_splitmix64((stream << 16) | (uint64_t)index));
    return (double)(bits >> 11) * (1.0 / 9007199254740992.0);
}

static double normal(uint64_t key, uint64_t stream, unsigned i)
{
    double u1 = cell_uniform(key, stream, 2 * i), u2 = cell_uniform(key, stream, 2 * i + 1);
    return sqrt(-2.0 * log(1.0 - u1)) * cos((2.0 * PI) * u2);
}

uint64_t cell_episode_key(uint64_t seed, uint64_t episode)
{
    return cell_splitmix64(cell_splitmix64(seed) ^ episode);
}

void cell_defaults(sim_cell *c)
{
    memset(c, 0, sizeof *c);
    c->period_s = 0.01;
}

typedef struct {
    const char *name;
    size_t offset;
} cell_param;

#define P(f) {#f, offsetof(sim_cell, f)}
static const cell_param PARAMS[] = {
    P(latency_periods), P(late_probability), P(wrench_lag_s), P(force_noise_n), P(torque_noise_nm),
    P(force_bias_n), P(torque_bias_nm), P(force_drift_n_per_sqrt_s), P(torque_drift_nm_per_sqrt_s),
    P(force_resolution_n), P(torque_resolution_nm), P(compensation_error_n), P(pose_resolution_um),
    P(angle_resolution_deg), P(hole_position_error_um), P(hole_angle_error_deg), P(nominal_clearance_um),
    P(period_s),
};
#undef P

static int number(const char *text, double *out)
{
    char *end;
    double v = strtod(text, &end);
    if (end == text || !isfinite(v)) return -1;
    *out = v;
    return (int)(end - text);
}

int cell_set(sim_cell *c, const char *assignment)
{
    const char *eq = strchr(assignment, '=');
    size_t n, i;
    if (eq == NULL) return -1;
    n = (size_t)(eq - assignment);
    if (n == 4 && strncmp(assignment, "seed", 4) == 0) {
        char *end;
        unsigned long long v = strtoull(eq + 1, &end, 10);
        if (end == eq + 1 || *end != '\0') return -1;
        c->seed = (uint64_t)v;
        return 0;
    }
    if ((n == 18 && strncmp(assignment, "clearance_range_um", n) == 0) ||
        (n == 14 && strncmp(assignment, "friction_range", n) == 0)) {
        double *range = assignment[0] == 'c' ? c->clearance_range_um : c->friction_range;
        int k = number(eq + 1, &range[0]);
        if (k < 0 || eq[1 + k] != ':' || number(eq + 2 + k, &range[1]) < 0) return -1;
        if (assignment[0] == 'c') c->clearance_varies = 1;
        else c->friction_varies = 1;
        c->active = 1;
        return 0;
    }
    for (i = 0; i < sizeof PARAMS / sizeof PARAMS[0]; i++) {
        if (strlen(PARAMS[i].name) == n && strncmp(assignment, PARAMS[i].name, n) == 0) {
            double *field = (double *)(void *)((char *)c + PARAMS[i].offset);
            int k = number(eq + 1, field);
            if (k < 0 || eq[1 + k] != '\0') return -1;
            if (strcmp(PARAMS[i].name, "nominal_clearance_um") != 0 && strcmp(PARAMS[i].name, "period_s") != 0 &&
                *field != 0.0) {
                c->active = 1;
            }
            return 0;
        }
    }
    return -1;
}

const char *cell_check(const sim_cell *c)
{
    size_t i;
    for (i = 0; i < sizeof PARAMS / sizeof PARAMS[0]; i++) {
        const double *v = (const double *)(const void *)((const char *)c + PARAMS[i].offset);
        if (*v < 0.0) return PARAMS[i].name;
    }
    if (c->latency_periods != floor(c->latency_periods) || c->latency_periods > PEG_CELL_MAX_LATENCY) {
        return "latency_periods";
    }
    if (c->late_probability > 1.0) return "late_probability";
    if (c->period_s <= 0.0) return "period_s";
    if (c->clearance_varies && !(c->clearance_range_um[0] > 0 && c->clearance_range_um[0] <= c->clearance_range_um[1])) {
        return "clearance_range_um";
    }
    if (c->friction_varies && !(c->friction_range[0] > 0 && c->friction_range[0] <= c->friction_range[1])) {
        return "friction_range";
    }
    if (c->clearance_varies && c->nominal_clearance_um <= 0.0) return "nominal_clearance_um";
    return NULL;
}

static mjtNum *model_field(mjModel *m, int i, int *size)
{
    switch (i) {
    case 0: *size = 3 * m->ngeom; return m->geom_pos;
    case 1: *size = 3 * m->ngeom; return m->geom_size;
    case 2: *size = 6 * m->ngeom; return m->geom_aabb;
    case 3: *size = m->ngeom; return m->geom_rbound;
    default: *size = 6 * m->nbvhstatic; return m->bvh_aabb;
    }
}

void cell_open(sim_cell *c, mjModel *m, const char *wider_path, const int wrench_ids[6])
{
    int i, k;
    memcpy(c->wrench_ids, wrench_ids, sizeof c->wrench_ids);
    if (!c->clearance_varies) return;
    mjModel *wider = wider_path != NULL ? mj_loadModel(wider_path, NULL) : NULL;
    if (wider == NULL || wider->ngeom != m->ngeom || wider->nbvhstatic != m->nbvhstatic) {
        fprintf(stderr, "peg-controller-sim: a varying clearance needs --model-wider, the model 1 um wider "
                        "(%s)\n", wider_path != NULL ? wider_path : "missing");
        exit(1);
    }
    c->nfield = 5;
    for (i = 0; i < 5; i++) {
        int size;
        mjtNum *now = model_field(m, i, &size), *other = model_field(wider, i, &size);
        c->field[i] = now;
        c->size[i] = size;
        c->base[i] = malloc(sizeof(mjtNum) * (size_t)(size > 0 ? size : 1));
        c->gradient[i] = malloc(sizeof(mjtNum) * (size_t)(size > 0 ? size : 1));
        if (c->base[i] == NULL || c->gradient[i] == NULL) {
            fprintf(stderr, "peg-controller-sim: out of memory for %s\n", FIELDS[i]);
            exit(1);
        }
        for (k = 0; k < size; k++) {
            c->base[i][k] = now[k];
            c->gradient[i][k] = (other[k] - now[k]) / 1.0; /* cell.py: CLEARANCE_STEP_UM */
        }
    }
    mj_deleteModel(wider);
}

void cell_close(sim_cell *c)
{
    int i;
    for (i = 0; i < c->nfield; i++) {
        free(c->base[i]);
        free(c->gradient[i]);
    }
    c->nfield = 0;
}

void cell_start(sim_cell *c, mjModel *m, uint64_t episode, const double start[6], double true_start[6])
{
    uint64_t key = cell_episode_key(c->seed, episode);
    double z[13];
    int i, k;
    c->key = key;
    for (i = 0; i < 13; i++) z[i] = normal(key, 0, N_EPISODE + (unsigned)i);
    c->clearance_um = c->clearance_varies
        ? c->clearance_range_um[0] + cell_uniform(key, 0, U_CLEARANCE) * (c->clearance_range_um[1] - c->clearance_range_um[0])
        : c->nominal_clearance_um;
    c->friction = c->friction_varies
        ? c->friction_range[0] + cell_uniform(key, 0, U_FRICTION) * (c->friction_range[1] - c->friction_range[0])
        : 0.0;
    for (i = 0; i < 3; i++) {
        c->bias[i] = z[i] * c->force_bias_n;
        c->bias[3 + i] = z[3 + i] * c->torque_bias_nm;
        c->hole[i] = z[7 + i] * c->hole_position_error_um * 1e-3;
        c->hole[3 + i] = z[10 + i] * c->hole_angle_error_deg;
    }
    c->compensation = z[6] * c->compensation_error_n;
    peg_rpy_to_matrix(c->hole + 3, c->rot); /* R = Rz Ry Rx, as the Python cell builds it */
    memset(c->drift, 0, sizeof c->drift);
    memset(c->queue, 0, sizeof c->queue);
    c->commands = 0;
    c->observations = 0;
    for (i = 0; i < 6; i++) true_start[i] = start[i] + c->hole[i];
    if (c->clearance_varies) {
        double d = c->clearance_um - c->nominal_clearance_um;
        for (i = 0; i < c->nfield; i++) {
            for (k = 0; k < c->size[i]; k++) c->field[i][k] = c->base[i][k] + d * c->gradient[i][k];
        }
    }
    if (c->friction_varies) {
        for (i = 0; i < m->ngeom; i++) m->geom_friction[3 * i] = c->friction;
    }
    if (c->wrench_lag_s > 0.0) {
        for (i = 0; i < 6; i++) m->actuator_dynprm[mjNDYN * c->wrench_ids[i]] = c->wrench_lag_s > 1e-12 ? c->wrench_lag_s : 1e-12;
    }
}

static void rotate(const double r[9], const double v[3], double out[3])
{
    int i;
    for (i = 0; i < 3; i++) out[i] = (r[3 * i] * v[0] + r[3 * i + 1] * v[1]) + r[3 * i + 2] * v[2];
}

void cell_command(sim_cell *c, const double wrench[6], double target[6])
{
    const int h = (int)c->latency_periods + 2;
    long j;
    int late = 0, i;
    double *slot = c->queue[c->commands % h];
    rotate(c->rot, wrench, slot);
    rotate(c->rot, wrench + 3, slot + 3);
    if (c->late_probability > 0.0) {
        late = cell_uniform(c->key, (uint64_t)c->commands + 1, U_LATE) < c->late_probability;
    }
    j = c->commands - (long)c->latency_periods - late;
    for (i = 0; i < 6; i++) target[i] = j >= 0 ? c->queue[j % h][i] : 0.0;
    c->commands++;
}

static double quantise(double x, double step)
{
    return step > 0.0 ? floor(x / step + 0.5) * step : x;
}

void cell_observe(sim_cell *c, double pose[6], double wrench[6], const mjtNum *xmat)
{
    int i;
    double noise[6], drift[6], steps[6];
    for (i = 0; i < 3; i++) {
        noise[i] = c->force_noise_n;
        noise[3 + i] = c->torque_noise_nm;
        drift[i] = c->force_drift_n_per_sqrt_s;
        drift[3 + i] = c->torque_drift_nm_per_sqrt_s;
    }
    if (c->force_noise_n > 0 || c->torque_noise_nm > 0 || c->force_drift_n_per_sqrt_s > 0 ||
        c->torque_drift_nm_per_sqrt_s > 0) {
        uint64_t stream = (uint64_t)c->observations + 1;
        for (i = 0; i < 6; i++) {
            double zn = normal(c->key, stream, (unsigned)i), zd = normal(c->key, stream, 6u + (unsigned)i);
            double step = c->observations > 0 ? zd * drift[i] * sqrt(c->period_s) : 0.0;
            c->drift[i] = c->drift[i] + step;
            wrench[i] += c->drift[i] + zn * noise[i];
        }
    }
    for (i = 0; i < 6; i++) wrench[i] += c->bias[i];
    for (i = 0; i < 3; i++) wrench[i] += c->compensation * xmat[6 + i];
    for (i = 0; i < 3; i++) {
        wrench[i] = quantise(wrench[i], c->force_resolution_n);
        wrench[3 + i] = quantise(wrench[3 + i], c->torque_resolution_nm);
        steps[i] = c->pose_resolution_um * 1e-3;
        steps[3 + i] = c->angle_resolution_deg;
    }
    for (i = 0; i < 6; i++) pose[i] = quantise(pose[i] - c->hole[i], steps[i]);
    c->observations++;
}
