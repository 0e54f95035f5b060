/* The robot of the Linux builds: the task's MuJoCo model (written by the Python side as a
 * .mjb), placed and stepped exactly as peg-robot-emulator does (peg_torchrl/envs/task.py). */
#ifndef PEG_SIM_ROBOT_H
#define PEG_SIM_ROBOT_H

#include <mujoco/mujoco.h>

#include "peg/core.h"
#include "sim_cell.h"

#define NJ 6

typedef struct {
    mjModel *m;
    mjData *d;
    int tip;
    int force_adr, torque_adr;
    int contacts_adr;
    int qpos[NJ];
    int target_ctrl[NJ], wrench_ctrl[NJ];
    int substeps;
    double max_penetration_um;
    int warnings[3];
    double max_abs_applied[6];
    double max_applied_norm[2]; /* the largest applied force (N) and torque (N m) norms */
    sim_cell *cell; /* the non-ideal cell, or NULL */
    uint64_t episodes; /* robot_place calls after the first (a cell's episode number) */
} sim_robot;

/* Load the model (exits with a message when it cannot); cell: a non-ideal cell (cell_set
 * done; wider_path its model 1 um wider when the clearance varies) or NULL. */
void robot_open(sim_robot *r, const char *path, int substeps, double max_penetration_um, sim_cell *cell,
                const char *wider_path);
void robot_close(sim_robot *r);
/* The task's start_episode: the tip at pose (mm, deg), at rest, springs centred there (with
 * a cell: its next episode, the pose in the estimated hole frame). */
void robot_place(sim_robot *r, const double pose[6]);
/* Pose (mm, deg), wrist wrench (N, N m) and penetration (µm) now: one reading of the sensors
 * (with a cell, their errors; once per control period). */
void robot_sense(sim_robot *r, peg_sensors *s);
/* Where a placement put the peg, in the terms robot_place takes its target: the tip's x, y, z
 * (mm) and the three hinges' angles (deg), which robot_place sets from roll, pitch, yaw (the
 * model's convention; the sensed angles are the tip frame's Rz Ry Rx angles, which differ
 * from them at second order). With a cell, in its estimated hole frame. */
void robot_placed_pose(const sim_robot *r, double pose[6]);
void robot_set_wrench(sim_robot *r, const double w[6]);
/* n substeps with the applied wrench w; 1 when the physics failed. */
int robot_steps(sim_robot *r, const double w[6], int n);
/* One control period (substeps) with the applied wrench w; 1 when the physics failed. */
int robot_period(sim_robot *r, const double w[6]);

#endif
