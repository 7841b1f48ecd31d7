"""Plant dynamics f(x, u) as CasADi expressions, and the fixed-step integrator.

State x = [X, Y, yaw, vx, vy, r, delta] (body-frame velocities at the CoG),
input u = [v_cmd, delta_cmd, a_ff]: the race stack's Ackermann command (speed
and steering angle) plus an acceleration feed-forward. The dynamic single-track model with Pacejka
lateral forces and longitudinal load transfer is blended into a kinematic
bicycle with the F1TENTH simulator's weight 0.5 (1 + tanh((v - center) /
width)), so the car can stand still and reverse. Longitudinal tyre slip is not modelled: the
drive applies the commanded acceleration within the car's limits.
"""

from __future__ import annotations

import casadi as ca

from robotxr1_cli.env.sim.vehicle import VehicleParams

G = 9.81
NX, NU = 7, 3
STEER_GAIN = 60.0  # [1/s] servo stiffness before the rate limit
KIN_RELAX = 0.05  # [s] kinematic lateral states relax to their geometric values


def _pacejka(alpha, Fz, coeffs, mu):
    B, C, D, E = coeffs
    return mu * Fz * D * ca.sin(C * ca.atan(B * alpha - E * (B * alpha - ca.atan(B * alpha))))


def dynamics(x, u, vp: VehicleParams):
    """Returns (xdot, a_lon_applied).

    u = [v_cmd, delta_cmd, a_ff]: the Ackermann command of the race stack
    (speed and steering angle) plus an acceleration feed-forward. The drive
    is the F1TENTH simulator's speed loop: a = a_ff + speed_gain * (v_cmd -
    vx) within the car's acceleration limit while the command is ahead of the
    speed, and full braking (decel_max) whenever the car moves faster than
    the command in its direction of travel.
    """
    _, _, yaw, vx, vy, r, delta = (x[i] for i in range(NX))
    v_cmd, delta_cmd, a_ff = u[0], u[1], u[2]
    L = vp.wheelbase
    dif = v_cmd - vx
    a_p = ca.fmin(ca.fmax(a_ff + vp.speed_gain * dif, -vp.accel_max), vp.accel_max)
    a = ca.if_else(ca.logic_and(vx > 0, dif < 0), -vp.decel_max,
                   ca.if_else(ca.logic_and(vx < 0, dif > 0), vp.decel_max, a_p))
    ddelta = ca.fmin(ca.fmax(STEER_GAIN * (delta_cmd - delta), -vp.steer_rate_max), vp.steer_rate_max)

    # dynamic single track
    Fzf = vp.m * (G * vp.l_r - a * vp.h_cg) / L
    Fzr = vp.m * (G * vp.l_f + a * vp.h_cg) / L
    vxs = ca.fmax(vx, 0.5)  # slip angles need a forward speed; below it the kinematic model carries the car
    alpha_f = delta - ca.atan2(vy + vp.l_f * r, vxs)
    alpha_r = -ca.atan2(vy - vp.l_r * r, vxs)
    Fyf = _pacejka(alpha_f, Fzf, vp.pacejka_front, vp.mu)
    Fyr = _pacejka(alpha_r, Fzr, vp.pacejka_rear, vp.mu)
    vx_dot_d = a - Fyf * ca.sin(delta) / vp.m + r * vy
    vy_dot_d = (Fyr + Fyf * ca.cos(delta)) / vp.m - r * vx
    r_dot_d = (vp.l_f * Fyf * ca.cos(delta) - vp.l_r * Fyr) / vp.I_z

    # kinematic bicycle in the same states
    tan_d = ca.tan(delta)
    dtan = ddelta / ca.cos(delta) ** 2
    vy_kin = vx * tan_d * vp.l_r / L
    r_kin = vx * tan_d / L
    vx_dot_k = a
    vy_dot_k = vp.l_r / L * (a * tan_d + vx * dtan) + (vy_kin - vy) / KIN_RELAX
    r_dot_k = (a * tan_d + vx * dtan) / L + (r_kin - r) / KIN_RELAX

    w = 0.5 * (1 + ca.tanh((vx - vp.blend_v_center) / vp.blend_v_width))
    xdot = ca.vertcat(
        vx * ca.cos(yaw) - vy * ca.sin(yaw),
        vx * ca.sin(yaw) + vy * ca.cos(yaw),
        r,
        w * vx_dot_d + (1 - w) * vx_dot_k,
        w * vy_dot_d + (1 - w) * vy_dot_k,
        w * r_dot_d + (1 - w) * r_dot_k,
        ddelta,
    )
    return xdot, a


def rk4(f, x, u, h):
    """One classical Runge-Kutta step of ``x' = f(x, u)`` over ``h`` seconds with the input ``u`` held."""
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def build_chunk(vp: VehicleParams, h: float = 0.002, substeps: int = 5, chunks: int = 5) -> ca.Function:
    """One CasADi call advances ``chunks`` x ``substeps`` x ``h`` seconds.

    Returns F(x0, u) -> (X [NX x chunks], IMU [3 x chunks]) with the state and
    the IMU at the end of each chunk: ax (the speed loop's acceleration, as
    the F1TENTH simulator publishes it), dvy/dt (lateral, without the
    centripetal term) and vx * r (the centripetal term). The input is held
    over the call (one MPC period).
    """
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    xdot, a = dynamics(x, u, vp)
    f = ca.Function("f", [x, u], [xdot])
    fa = ca.Function("fa", [x, u], [xdot, a])
    xk = x
    for _ in range(substeps):
        xk = rk4(f, xk, u, h)
    xd, ak = fa(xk, u)
    imu = ca.vertcat(ak, xd[4], xk[3] * xk[5])
    step = ca.Function("step", [x, u], [xk, imu])
    acc = step.mapaccum("chunks", chunks, [0], [0])
    x0 = ca.MX.sym("x0", NX)
    uu = ca.MX.sym("u", NU)
    xs, imus = acc(x0, ca.repmat(uu, 1, chunks))
    return ca.Function("plant", [x0, uu], [xs, imus])
