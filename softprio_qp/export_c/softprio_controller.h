/* softprio_qp: the torque controller of a learned run, as plain C (written by softprio export).
 *
 *     u = f(t, q, qd)
 *
 * t   time since the start of the mission [s]: it selects the control step k = round(t / DT)
 *     (held at the last step after the horizon), hence the priorities of the learned profile and
 *     the tasks' references at that step;
 * q   joint angles [rad, or m for a prismatic joint], SOFTPRIO_NQ of them, in the model's joint
 *     order (softprio_joint_name(i)); on a floating base (SOFTPRIO_FLOATING) the configuration:
 *     the base's position [m] and unit quaternion (x, y, z, w) in the world, then the joints'
 *     angles (SOFTPRIO_NQ = SOFTPRIO_NV + 1);
 * qd  joint velocities [rad/s or m/s], SOFTPRIO_NV of them (on a floating base the base's twist
 *     in its own frame first, linear then angular);
 * u   the torques [N.m or N] written by the call, same order.
 *
 * The references (the goal, the tasks' paths, a moving obstacle's path) are those of the run,
 * tabulated per control step as the learning run used them. A loop that knows better (a goal
 * seen by a camera, an obstacle tracked live) fills a step's data with softprio_step_data(),
 * overwrites the reference entries (their offsets are in softprio_model.h) and calls
 * softprio_control_data().
 *
 * Every call checks every input it reads and returns a status (SOFTPRIO_STATUS_*, below):
 *
 *   0  SOFTPRIO_OK           u is the controller's own torques, every one finite;
 *   1  SOFTPRIO_QP_FAILED    its QP failed: u is its fallback, gravity compensation clipped to the
 *                            effort limits (finite);
 *  -1  SOFTPRIO_BAD_INPUT    t, q, qd or a step's data is not finite, a pointer is null, a joint
 *                            is further than SOFTPRIO_Q_MARGIN outside its range (softprio_q_lower,
 *                            softprio_q_upper), a speed is above SOFTPRIO_MAX_SPEED, a floating
 *                            base's quaternion is not a unit one (SOFTPRIO_QUATERNION_TOL on its
 *                            squared norm), or a step's data names a step outside
 *                            0 .. SOFTPRIO_N_STEPS - 1;
 *  -2  SOFTPRIO_NO_MEMORY    the generated code's memory could not be taken (softprio_init);
 *  -3  SOFTPRIO_NOT_FINITE   the step computed torques that are not finite (an overflow).
 *
 * On a negative status u is set to zeros, whatever the controller computed: with an input that
 * cannot be trusted there is no state to compensate gravity at (the last valid state's gravity
 * torque would hold a robot that has since moved, or a sensor that has failed), and a zero
 * command lets the drives' own safety (brakes, a supervisor's stop) take over. Status 0 means the
 * controller's torques and nothing else.
 *
 * A controller with a disturbance observer (SOFTPRIO_N_CARRIED > 0: observer_gain, see the
 * Transfer page) carries its estimate of the torque the model misses from one call to the next:
 * call it once per control period, in order, with the state measured at that period (its
 * estimate is the momentum balance between consecutive calls). softprio_reset() forgets it (the
 * next call is a rollout's first step: the estimate is zero); softprio_init() resets it. A
 * refused call (a negative status) leaves it as it was.
 *
 * Not reentrant: the work memory is static. Call from one thread (the control loop's). Nothing
 * is allocated after softprio_init(): a QP controller's DAQP workspaces are set up there (it runs
 * every step once, at rest in the mission's start softprio_q_start) and kept, each solve reading its
 * QP into them. No iteration runs but the QP solver's active-set loop, bounded by DAQP's
 * iteration limit.
 */
#ifndef SOFTPRIO_CONTROLLER_H
#define SOFTPRIO_CONTROLLER_H

#include "softprio_model.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SOFTPRIO_OK 0
#define SOFTPRIO_QP_FAILED 1
#define SOFTPRIO_BAD_INPUT (-1)
#define SOFTPRIO_NO_MEMORY (-2)
#define SOFTPRIO_NOT_FINITE (-3)

/* Once before the loop: takes the generated code's memory (a QP solver's workspace). 0 on success. */
int softprio_init(void);

/* The torques u at time t from the joint angles q and velocities qd (see above). */
int softprio_control(double t, const double *q, const double *qd, double *u);

/* The step data of time t (SOFTPRIO_N_DATA values): the column softprio_control uses. */
void softprio_step_data(double t, double *d);

/* The torques from a step's data d (softprio_step_data, possibly edited), q and qd. */
int softprio_control_data(const double *d, const double *q, const double *qd, double *u);

/* Forgets the state carried across calls (a disturbance observer's estimate; nothing else
 * carries one): the next call starts as the first step of a rollout. */
void softprio_reset(void);

/* After the loop: gives the memory back. */
void softprio_release(void);

/* Each configuration entry's range [rad or m] (+-1e6 for a joint without one, a floating base's
 * position; +-1 for its quaternion): a state further than SOFTPRIO_Q_MARGIN outside it is refused
 * (SOFTPRIO_BAD_INPUT). */
extern const double softprio_q_lower[SOFTPRIO_NQ];
extern const double softprio_q_upper[SOFTPRIO_NQ];
/* The mission's start (SOFTPRIO_NQ), where softprio_init() sets the QP workspaces up. */
extern const double softprio_q_start[SOFTPRIO_NQ];

/* What the model is, for a caller that links the library (the Python ctypes loader does). */
int softprio_nv(void);
int softprio_nq(void);
int softprio_n_data(void);
int softprio_n_steps(void);
double softprio_dt(void);
const char *softprio_joint_name(int i);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* SOFTPRIO_CONTROLLER_H */
