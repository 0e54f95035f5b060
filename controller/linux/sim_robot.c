#define _POSIX_C_SOURCE 200809L

#include "sim_robot.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const JOINTS[NJ] = {"slide_x", "slide_y", "slide_z", "hinge_x", "hinge_y", "hinge_z"};
static const double PI = 3.14159265358979323846;



static int must_id(const mjModel *m, int type, const char *name)
{
    int id = mj_name2id(m, type, name);
    if (id < 0) {
        fprintf(stderr, "peg-controller-sim: the model has no %s\n", name);
        exit(1);
    }
    return id;
}

void robot_open(sim_robot *r, const char *path, int substeps, double max_penetration_um, sim_cell *cell,
                const char *wider_path)
{
    char name[64];
    int i;
    memset(r, 0, sizeof *r);
    r->m = mj_loadModel(path, NULL);
    if (r->m == NULL) {
        fprintf(stderr, "peg-controller-sim: cannot load the model %s\n", path);
        exit(1);
    }
    r->d = mj_makeData(r->m);
    r->tip = must_id(r->m, mjOBJ_SITE, "tip");
    r->force_adr = r->m->sensor_adr[must_id(r->m, mjOBJ_SENSOR, "wrist_force")];
    r->torque_adr = r->m->sensor_adr[must_id(r->m, mjOBJ_SENSOR, "wrist_torque")];
    r->contacts_adr = r->m->sensor_adr[must_id(r->m, mjOBJ_SENSOR, "peg_contacts")];
    for (i = 0; i < NJ; i++) {
        r->qpos[i] = r->m->jnt_qposadr[must_id(r->m, mjOBJ_JOINT, JOINTS[i])];
        snprintf(name, sizeof name, "impedance_%s", JOINTS[i]);
        r->target_ctrl[i] = must_id(r->m, mjOBJ_ACTUATOR, name);
        snprintf(name, sizeof name, "wrench_%s", JOINTS[i]);
        r->wrench_ctrl[i] = must_id(r->m, mjOBJ_ACTUATOR, name);
    }
    r->substeps = substeps;
    r->max_penetration_um = max_penetration_um;
    if (cell != NULL && cell->active) {
        r->cell = cell;
        cell_open(cell, r->m, wider_path, r->wrench_ctrl);
    }
}

static void read_warnings(const sim_robot *r, int out[3])
{
    out[0] = r->d->warning[mjWARN_BADQACC].number;
    out[1] = r->d->warning[mjWARN_BADQPOS].number;
    out[2] = r->d->warning[mjWARN_BADQVEL].number;
}

/* Roll, pitch, yaw (R = Rz Ry Rx), degrees, of a row-major rotation matrix, as the Python rpy_deg:
 * each angle times the one constant 180/pi, as math.degrees rounds it (x * 180 / pi rounds twice
 * and differs from it in the last bit for about a quarter of the angles). */
static void rpy_deg(const mjtNum *r, double out[3])
{
    double s = -r[6];
    s = s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s);
    out[0] = atan2(r[7], r[8]) * (180.0 / PI);
    out[1] = asin(s) * (180.0 / PI);
    out[2] = atan2(r[3], r[0]) * (180.0 / PI);
}

static void robot_pose(const sim_robot *r, double pose[6])
{
    const mjtNum *p = r->d->site_xpos + 3 * r->tip;
    pose[0] = 1e3 * p[0];
    pose[1] = 1e3 * p[1];
    pose[2] = 1e3 * p[2];
    rpy_deg(r->d->site_xmat + 9 * r->tip, pose + 3);
}

static double penetration_um(const sim_robot *r)
{
    const mjtNum *c = r->d->sensordata + r->contacts_adr;
    double depth = -1e6 * c[4];
    return (c[0] > 0 && depth > 0.0) ? depth : 0.0;
}

void robot_sense(sim_robot *r, peg_sensors *s)
{
    int i;
    robot_pose(r, s->pose);
    for (i = 0; i < 3; i++) {
        s->wrench[i] = -r->d->sensordata[r->force_adr + i];
        s->wrench[3 + i] = -r->d->sensordata[r->torque_adr + i];
    }
    s->penetration_um = penetration_um(r);
    if (r->cell != NULL) cell_observe(r->cell, s->pose, s->wrench, r->d->site_xmat + 9 * r->tip);
}

void robot_set_wrench(sim_robot *r, const double w[6])
{
    int i;
    for (i = 0; i < NJ; i++) {
        r->d->ctrl[r->wrench_ctrl[i]] = w[i];
    }
}

static void forward_without_actuation(sim_robot *r)
{
    int flags = r->m->opt.disableflags;
    r->m->opt.disableflags = flags | mjDSBL_ACTUATION;
    mj_forward(r->m, r->d);
    r->m->opt.disableflags = flags;
}

/* The task's start_episode: the tip at pose, at rest, springs centred there. */
void robot_place(sim_robot *r, const double commanded[6])
{
    double q[NJ], pose[6];
    int i, k;
    memcpy(pose, commanded, sizeof pose);
    if (r->cell != NULL) { /* the first placement (before any RESET) and the first RESET are episode 0 */
        cell_start(r->cell, r->m, r->episodes > 0 ? r->episodes - 1 : 0, commanded, pose);
    }
    r->episodes++;
    for (i = 0; i < 3; i++) {
        q[i] = pose[i] * 1e-3;
        q[3 + i] = pose[3 + i] * (PI / 180.0); /* as numpy.radians rounds it */
    }
    /* as dm_control's reset_context around the task's start_episode: reset, a forward pass
     * without actuation, the placement, and another forward pass without actuation */
    mj_resetData(r->m, r->d);
    forward_without_actuation(r);
    for (k = 0; k < 2; k++) { /* with the rotation centre above the tip, a tilt moves it */
        for (i = 0; i < NJ; i++) r->d->qpos[r->qpos[i]] = q[i];
        mj_forward(r->m, r->d);
        for (i = 0; i < 3; i++) q[i] += pose[i] * 1e-3 - r->d->site_xpos[3 * r->tip + i];
    }
    for (i = 0; i < NJ; i++) r->d->qpos[r->qpos[i]] = q[i];
    for (i = 0; i < r->m->nv; i++) r->d->qvel[i] = 0.0;
    for (i = 0; i < NJ; i++) {
        r->d->ctrl[r->target_ctrl[i]] = q[i];
        r->d->ctrl[r->wrench_ctrl[i]] = 0.0;
    }
    mj_forward(r->m, r->d);
    read_warnings(r, r->warnings);
    forward_without_actuation(r);
}

void robot_placed_pose(const sim_robot *r, double pose[6])
{
    int i;
    robot_pose(r, pose);
    for (i = 0; i < 3; i++) pose[3 + i] = r->d->qpos[r->qpos[3 + i]] * (180.0 / PI);
    if (r->cell != NULL) {
        for (i = 0; i < 6; i++) pose[i] -= r->cell->hole[i];
    }
}

int robot_period(sim_robot *r, const double w[6])
{
    return robot_steps(r, w, r->substeps);
}

void robot_close(sim_robot *r)
{
    if (r->cell != NULL) cell_close(r->cell);
    mj_deleteData(r->d);
    mj_deleteModel(r->m);
    r->d = NULL;
    r->m = NULL;
}

int robot_steps(sim_robot *r, const double commanded[6], int n)
{
    int i, now[3], failed = 0;
    double sum = 0.0, w[6];
    memcpy(w, commanded, sizeof w);
    if (r->cell != NULL) cell_command(r->cell, commanded, w);
    robot_set_wrench(r, w);
    for (i = 0; i < 6; i++) {
        if (fabs(commanded[i]) > r->max_abs_applied[i]) r->max_abs_applied[i] = fabs(commanded[i]);
    }
    for (i = 0; i < 2; i++) {
        const double *v = commanded + 3 * i;
        double norm = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        if (norm > r->max_applied_norm[i]) r->max_applied_norm[i] = norm;
    }
    for (i = 0; i < n; i++) {
        mj_step(r->m, r->d);
    }
    read_warnings(r, now);
    for (i = 0; i < 3; i++) {
        if (now[i] > r->warnings[i]) failed = 1;
        r->warnings[i] = now[i];
    }
    for (i = 0; i < r->m->nq; i++) sum += r->d->qpos[i];
    if (!isfinite(sum)) failed = 1;
    if (penetration_um(r) > r->max_penetration_um) failed = 1;
    return failed;
}

