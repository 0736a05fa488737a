/*
 * examples/c/main.c: a controller exported by gainbench, called as a robot program calls it.
 *
 *   gainbench export examples/paper_nonlinear.toml --out exported
 *   gcc -std=c99 -O2 -I exported examples/c/main.c exported/gainbench_controller.c -lm -o controller_demo
 *   ./controller_demo
 *
 * Every control period a robot's loop reads the reference at the period's time, measures q and
 * q', and sends the torque gb_torque returns (here: one period at t = 0.5 s, the arm 0.01 rad
 * behind the reference). Nothing is allocated and nothing global is written: the two calls are
 * safe in a real-time thread.
 */
#include <math.h>
#include <stdio.h>

#include "gainbench_controller.h"

static void print_torque(const char *what, int status, const double tau[])
{
    int i;
    printf("%s: status %d\n", what, status);
    for (i = 0; i < GB_NUM_JOINTS; ++i) {
        printf("  tau[%d] = %.17g N m\n", i, tau[i]);
    }
}

int main(void)
{
    double q_d[GB_NUM_JOINTS], v_d[GB_NUM_JOINTS], a_d[GB_NUM_JOINTS];
    double q[GB_NUM_JOINTS], v[GB_NUM_JOINTS], tau[GB_NUM_JOINTS];
    const double t = 0.5; /* s since the start of the trajectory */
    int i, status;

    printf("%d joints, designed for %g Hz\n", GB_NUM_JOINTS, GB_SAMPLE_RATE_HZ);
    gb_reference(t, q_d, v_d, a_d); /* always returns 0 */
    for (i = 0; i < GB_NUM_JOINTS; ++i) {
        q[i] = q_d[i] - 0.01; /* what the encoders read */
        v[i] = v_d[i];
    }
    /* 0: tau is the controller's torque; 1: some joint was clipped to its torque limit (only a
       design with [scenario] saturate = true clips); -1: an input was not finite */
    status = gb_torque(q, v, q_d, v_d, a_d, tau);
    print_torque("at t = 0.5 s", status, tau);

    q[0] = NAN; /* a failed measurement is refused: status -1 and tau all zero */
    status = gb_torque(q, v, q_d, v_d, a_d, tau);
    print_torque("with q[0] = NaN", status, tau);
    return 0;
}
