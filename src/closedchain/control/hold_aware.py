"""Hold-aware computed torque: the computed-torque law evaluated for the interval its torque is held over.

The loop holds each torque for one control interval dt (zero-order hold). The paper's law is evaluated at the
sample t_k and state (z_k, zd_k); over the hold the state and the desired motion move on, so the realised
accelerations lag the commanded ones by about half an interval, and the tracking error grows in proportion to
dt. The midpoint form evaluates the same law for the middle of the hold instead:

1. the paper's law at the sample gives the model's accelerations zdd_0;
2. the state at t_m = t_k + dt/2 is predicted from them, z_m = z + zd dt/2 + zdd_0 dt^2/8 and
   zd_m = zd + zdd_0 dt/2 (:func:`predict_midpoint`; the spatial law moves its quaternion attitude by the
   exponential map instead, :func:`closedchain.spatial.control.predict_spatial_midpoint`);
3. the law at (z_m, zd_m), with u = pdd_d(t_m) + Kd (pd_d(t_m) - P zd_m) + Kp (p_d(t_m) - P z_m), gives new
   accelerations and the torque; steps 2-3 are repeated ``controller.hold_iterations`` times (default 2), each
   prediction from the accelerations of the solve before, and the last torque is held.

A constant torque gives, over the interval, about the accelerations it gives at its midpoint (the midpoint rule),
so the error per interval falls from first to second order in dt. As dt -> 0 both forms give the same torque.
See docs/controllers.md.
"""

from __future__ import annotations

from .._jit import inner_kernel

SAMPLE, MIDPOINT = 0, 1
HOLD_FORMS = {"sample": SAMPLE, "midpoint": MIDPOINT}
"""``controller.hold`` of a scenario -> the form of the law."""


@inner_kernel
def midpoint_rates(zd, zdd, dt, zd_m, zd_mean):
    """zd_m <- zd + zdd dt/2, the rates at the middle of the hold under the accelerations zdd, and zd_mean <- zd +
    zdd dt/4, their mean over the first half of the hold (outputs, (n,) each): a configuration moved at zd_mean for
    dt/2 is z + zd dt/2 + zdd dt^2/8, the mid-interval configuration. Configurations that are not vectors (the
    spatial object's attitude) are moved by their own exact step at zd_mean."""
    half = 0.5 * dt
    for i in range(zd.shape[0]):
        zd_m[i] = zd[i] + zdd[i] * half
        zd_mean[i] = zd[i] + zdd[i] * (0.5 * half)


@inner_kernel
def predict_midpoint(z, zd, zdd, dt, z_m, zd_m):
    """(z_m, zd_m): the state half an interval on under the accelerations zdd (outputs, (nz,) each)."""
    midpoint_rates(zd, zdd, dt, zd_m, z_m)  # z_m holds the mean rate until it is moved by it
    half = 0.5 * dt
    for i in range(z.shape[0]):
        z_m[i] = z[i] + z_m[i] * half


@inner_kernel
def move_command(u, du, u_nom):
    """u_nom <- u, then u += du: the command before and after a compensator's move (all (n,)). The
    hold-aware form moves the command of its last solve only (the predictions come from the unmoved one)."""
    for r in range(u.shape[0]):
        u_nom[r] = u[r]
        u[r] += du[r]
