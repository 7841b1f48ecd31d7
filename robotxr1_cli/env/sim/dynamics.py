"""Plant dynamics f(x, u) as CasADi expressions, and the fixed-step integrator.

State x = [X, Y, yaw, vx, vy, r, delta] (body-frame velocities at the CoG),
input u = [v_cmd, delta_cmd, a_ff]: the race stack's Ackermann command (speed
and steering angle) plus an acceleration feed-forward. The dynamic single-track model with Pacejka
lateral forces and longitudinal load transfer is blended into a kinematic
bicycle between ``blend_v_low`` and ``blend_v_high`` (forward speed), so the
car can stand still and reverse. Longitudinal tyre slip is not modelled: the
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
    is a P speed loop, a = a_ff + speed_gain * (v_cmd - vx), clipped to the
    car's limits.
    """
    _, _, yaw, vx, vy, r, delta = (x[i] for i in range(NX))
    v_cmd, delta_cmd, a_ff = u[0], u[1], u[2]
    L = vp.wheelbase
    a = ca.fmin(ca.fmax(a_ff + vp.speed_gain * (v_cmd - vx), -vp.decel_max), vp.accel_max)
    ddelta = ca.fmin(ca.fmax(STEER_GAIN * (delta_cmd - delta), -vp.steer_rate_max), vp.steer_rate_max)

    # dynamic single track
    Fzf = vp.m * (G * vp.l_r - a * vp.h_cg) / L
    Fzr = vp.m * (G * vp.l_f + a * vp.h_cg) / L
    vxs = ca.fmax(vx, 0.1)  # only used where the blend weight is > 0 (vx > blend_v_low)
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

    w = ca.fmin(ca.fmax((vx - vp.blend_v_low) / (vp.blend_v_high - vp.blend_v_low), 0.0), 1.0)
    w = w * w * (3 - 2 * w)  # smoothstep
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
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def build_chunk(vp: VehicleParams, h: float = 0.002, substeps: int = 5, chunks: int = 5) -> ca.Function:
    """One CasADi call advances ``chunks`` x ``substeps`` x ``h`` seconds.

    Returns F(x0, u) -> (X [NX x chunks], IMU [2 x chunks]) with the state and
    the IMU (ax, ay in the body frame, ay including vx * r) at the end of each
    chunk; the input is held over the call (one MPC period).
    """
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    xdot, _ = dynamics(x, u, vp)
    f = ca.Function("f", [x, u], [xdot])
    xk = x
    for _ in range(substeps):
        xk = rk4(f, xk, u, h)
    xd = f(xk, u)
    imu = ca.vertcat(xd[3] - xk[5] * xk[4], xd[4] + xk[3] * xk[5])
    step = ca.Function("step", [x, u], [xk, imu])
    acc = step.mapaccum("chunks", chunks, [0], [0])
    x0 = ca.MX.sym("x0", NX)
    uu = ca.MX.sym("u", NU)
    xs, imus = acc(x0, ca.repmat(uu, 1, chunks))
    return ca.Function("plant", [x0, uu], [xs, imus])
