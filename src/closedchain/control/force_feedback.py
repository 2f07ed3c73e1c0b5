"""Internal-force feedback: a PI loop on the measured internal force, added to the computed-torque law.

The computed-torque law sets the internal forces f_int = C^T lam (the components of the contact forces in the
null space of the grasp map, docs/internal-forces.md) to its input f_c open loop, through the controller's
model. With model error the realised internal force is off; the PI loop corrects the input from the force
sensor (contact forces at t_k with the previous torque still applied, as the neural compensator reads them):

    e_k = f_d - C(z_k)^T lam_sensor,    I_k = I_{k-1} + e_k dt,    f_c = f_d + Kp_f e_k + Ki_f I_k

At the first sample there is no reading yet and f_c = f_d. ``controller.force_kp`` [-] and ``force_ki``
[1/s] are 0 by default (the paper's open-loop internal force). See docs/controllers.md. The spatial law runs the
same PI law (:func:`force_pi`) on its internal wrench coordinates
(:func:`closedchain.spatial.control.internal_wrench_command`, docs/spatial.md).
"""

from __future__ import annotations

from .._jit import inner_kernel
from ..contact import internal_forces


@inner_kernel
def force_loop_off(k, kp, ki):
    """Whether the PI loop leaves the force input at f_d at sample k: at the first sample (no reading yet) and with
    both gains 0 (the default)."""
    return k == 0 or (kp == 0.0 and ki == 0.0)


@inner_kernel
def force_pi(f_d, f_meas, kp, ki, dt, integral, f_c):
    """f_c (n,) <- f_d + Kp e + Ki I with e = f_d - f_meas and I (n,) = ``integral`` + e dt, updated in place.

    The PI law alone, on internal forces (planar chains) or internal wrench coordinates (spatial chains, along
    :func:`closedchain.spatial.chain.internal_wrench_basis`) alike; dt [s] is the control interval."""
    for m in range(f_d.shape[0]):
        e = f_d[m] - f_meas[m]
        integral[m] += e * dt
        f_c[m] = f_d[m] + kp * e + ki * integral[m]


@inner_kernel
def force_command(model, z, lam_sensor, f_d, kp, ki, dt, k, integral, f_meas, f_c):
    """f_c (n_int,): the internal force the law is asked for at sample k; integral (n_int,) is updated.

    With both gains 0 (the default) the loop is off: f_c = f_d, and the sensor's reading is not even mapped.
    """
    if force_loop_off(k, kp, ki):
        for m in range(f_d.shape[0]):
            f_c[m] = f_d[m]
        return
    internal_forces(model, z, lam_sensor, f_meas)
    force_pi(f_d, f_meas, kp, ki, dt, integral, f_c)
