/* The non-ideal cell of the Linux build's robot: the same model, and the same random numbers,
 * as peg_torchrl/envs/cell.py (its docstring is the definition): the command's latency, late
 * commands and the hole estimate's rotation; the F/T sensor's bias, drift, noise, compensation
 * error and resolution; the pose's hole error and resolution; per-episode clearance (the hole's
 * geoms, affine in it) and friction; the wrench lag (the wrench actuators' filter). */
#ifndef PEG_SIM_CELL_H
#define PEG_SIM_CELL_H

#include <stdint.h>

#include <mujoco/mujoco.h>

/* the longest latency the queue holds, control periods */
#define PEG_CELL_MAX_LATENCY 64
#define PEG_CELL_HISTORY (PEG_CELL_MAX_LATENCY + 2)

typedef struct {
    /* the robot model (RobotModelConfig), set by cell_set */
    double latency_periods, late_probability, wrench_lag_s;
    double force_noise_n, torque_noise_nm, force_bias_n, torque_bias_nm;
    double force_drift_n_per_sqrt_s, torque_drift_nm_per_sqrt_s;
    double force_resolution_n, torque_resolution_nm, compensation_error_n;
    double pose_resolution_um, angle_resolution_deg, hole_position_error_um, hole_angle_error_deg;
    double clearance_range_um[2], friction_range[2];
    int clearance_varies, friction_varies;
    double nominal_clearance_um;
    uint64_t seed;
    double period_s;
    int active;
    /* the clearance fields at the nominal clearance and their gradient per µm (cell_open) */
    int nfield;
    mjtNum *field[5];
    mjtNum *base[5], *gradient[5];
    int size[5];
    int wrench_ids[6];
    /* the episode */
    uint64_t key;
    double clearance_um, friction;
    double bias[6], compensation, hole[6], rot[9], drift[6];
    double queue[PEG_CELL_HISTORY][6];
    long commands, observations;
} sim_cell;

/* Defaults (the ideal cell). */
void cell_defaults(sim_cell *c);
/* Set one parameter from "name=value" (a range: "name=low:high"); 0, or -1 when the name or the
 * value is invalid. */
int cell_set(sim_cell *c, const char *assignment);
/* Check the parameters (NULL) or name the first invalid one. */
const char *cell_check(const sim_cell *c);
/* Before the first episode: remember the model's clearance fields and, when the clearance
 * varies, their gradient from the model 1 µm wider at wider_path (allocates; exits on error). */
void cell_open(sim_cell *c, mjModel *m, const char *wider_path, const int wrench_ids[6]);
void cell_close(sim_cell *c);
/* Episode number `episode` (its key from the seed): draw it, write the parts and the lag into m,
 * and give the true start pose of the commanded one (mm, deg). */
void cell_start(sim_cell *c, mjModel *m, uint64_t episode, const double start[6], double true_start[6]);
/* The controller's target this period for the commanded wrench (N, N m). */
void cell_command(sim_cell *c, const double wrench[6], double target[6]);
/* The readings, in place, of the true pose (mm, deg) and wrench (N, N m) with the peg's
 * rotation xmat (row-major). */
void cell_observe(sim_cell *c, double pose[6], double wrench[6], const mjtNum *xmat);
/* SplitMix64, the uniform numbers and the episode key of cell.py. */
uint64_t cell_splitmix64(uint64_t x);
double cell_uniform(uint64_t key, uint64_t stream, unsigned index);
uint64_t cell_episode_key(uint64_t seed, uint64_t episode);

#endif
