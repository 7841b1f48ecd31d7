import numpy as np
import pytest

from robotxr1_cli.env.sim.dynamics import build_chunk
from robotxr1_cli.env.sim.simulator import COL, SimConfig, Simulator
from robotxr1_cli.env.sim.vehicle import load_vehicle

VP = load_vehicle("nuc2")
F = build_chunk(VP)


def _run(x, u, calls):
    for _ in range(calls):
        xs, imu = F(x, u)
        x = np.asarray(xs)[:, -1]
    return x, np.asarray(imu)[:, -1]


def test_preset_is_the_nuc2():
    assert VP.m == 3.54 and VP.l_f == 0.162 and VP.l_r == 0.145 and VP.pacejka_front[0] == 4.80


@pytest.mark.parametrize("v", [0.5, 3.0, 7.0])  # kinematic, blended, dynamic
def test_rolling_straight_keeps_its_speed(v):
    x, imu = _run(np.array([0, 0, 0, v, 0, 0, 0.0]), [v, 0.0, 0.0], 40)  # 2 s
    assert x[3] == pytest.approx(v, abs=1e-9)
    assert x[0] == pytest.approx(2.0 * v, rel=1e-6)
    assert abs(x[1]) < 1e-9 and abs(x[2]) < 1e-9
    assert np.allclose(imu, 0.0, atol=1e-9)


def test_low_speed_turn_radius_is_kinematic():
    delta = 0.2
    x, imu = _run(np.array([0, 0, 0, 0.5, 0, 0, delta]), [0.5, delta, 0.0], 60)
    radius = x[3] / x[5]
    assert radius == pytest.approx(VP.wheelbase / np.tan(delta), rel=1e-3)
    # in a steady turn the IMU's centripetal channel is v * r and the lateral dvy/dt vanishes
    assert imu[2] == pytest.approx(x[3] * x[5], rel=1e-3)
    assert abs(imu[1]) < 1e-3 and abs(imu[0]) < 1e-3


def test_high_speed_turn_understeers():
    delta = 0.1
    x, _ = _run(np.array([0, 0, 0, 4.0, 0, 0, delta]), [4.0, delta, 0.0], 60)
    assert x[3] / x[5] > VP.wheelbase / np.tan(delta)  # wider than kinematic: the NUC2 understeers


def test_reversing_at_minus_one():
    x, _ = _run(np.array([0, 0, 0, 0.0, 0, 0, 0.0]), [-1.0, 0.0, 0.0], 300)  # 15 s: the P loop's time constant is 1/0.6 s
    assert x[3] == pytest.approx(-1.0, abs=1e-3) and x[0] < -10.0


def test_speed_loop_is_the_f1tenth_simulators():
    # below the command: P control, kp = 2 a_max / max_speed = 0.6 per second, within a_max
    _, imu = _run(np.array([0, 0, 0, 2.0, 0, 0, 0.0]), [3.0, 0.0, 0.0], 1)
    assert imu[0] == pytest.approx(VP.speed_gain * (3.0 - 2.0), rel=0.05)
    _, imu = _run(np.array([0, 0, 0, 2.0, 0, 0, 0.0]), [12.0, 0.0, 0.0], 1)
    assert imu[0] == pytest.approx(VP.accel_max)
    # faster than the command, forwards or backwards: full braking
    x, imu = _run(np.array([0, 0, 0, 3.0, 0, 0, 0.0]), [2.0, 0.0, 0.0], 1)  # 50 ms
    assert x[3] == pytest.approx(3.0 - VP.decel_max * 0.05, abs=1e-9) and imu[0] == -VP.decel_max
    x, imu = _run(np.array([0, 0, 0, -1.0, 0, 0, 0.0]), [-0.5, 0.0, 0.0], 1)
    assert x[3] == pytest.approx(-1.0 + VP.decel_max * 0.05, abs=1e-9) and imu[0] == VP.decel_max


def test_steering_rate_limit():
    x, _ = _run(np.array([0, 0, 0, 1.0, 0, 0, 0.0]), [1.0, 0.4, 0.0], 1)  # 50 ms at 3.2 rad/s
    assert x[6] == pytest.approx(VP.steer_rate_max * 0.05, abs=1e-6)


def test_simulator_samples_at_50hz_and_detects_walls(oval):
    sim = Simulator(oval)
    sim.reset(s=oval.straight_start(), v=3.0)
    for _ in range(10):  # 0.5 s straight on: 25 samples
        assert sim.step(3.0, 0.0)
    tr = sim.trace()
    assert len(tr) == 25 and np.allclose(np.diff(tr[:, COL["t"]]), 0.02)
    assert tr[-1, COL["s_speed"]] == pytest.approx(3.0, abs=0.05)
    # heading at the wall ends in a collision, the car stops, nothing raises
    sim.reset(s=oval.straight_start(), v=3.0, heading_error=0.6)
    hit = False
    for _ in range(100):
        if not sim.step(3.0, 0.0):
            hit = True
            break
    assert hit and sim.collided and sim.x[3] == 0.0
    assert sim.trace()[-1, COL["collision"]] == 1.0


def test_halting_contact_stops_the_car_and_simulation_goes_on(oval):
    """The F1TENTH rule: at the wall speeds, yaw rate and steering are zeroed and time runs on; the car never passes it."""
    sim = Simulator(oval, SimConfig(contact="halt"))
    sim.reset(s=oval.straight_start(), v=3.0, heading_error=0.6)
    for _ in range(100):
        assert sim.step(3.0, 0.0)  # never ends the drive
    # pushing on re-touches the wall (each touch after a free period counts, as F1TENTH's TTC edge does)
    assert not sim.collided and sim.contacts >= 1
    assert sim.contact_s > 3.0 and sim.time == pytest.approx(5.0)
    assert -oval.d_right_at(sim.s) < sim.n < oval.d_left_at(sim.s)  # the car's centre stays on the track
    assert sim.x[3] == 0.0 and sim.x[6] == 0.0
    tr = sim.trace()
    assert len(tr) == 250 and tr[-1, COL["collision"]] == 1.0 and tr[-1, COL["s_speed"]] == 0.0
    with pytest.raises(ValueError, match="contact"):
        SimConfig(contact="bounce")


def test_steering_reaches_the_servo_one_period_late(oval):
    sim = Simulator(oval)
    sim.reset(s=oval.straight_start(), v=2.0)
    sim.step(2.0, 0.3)  # the race stack's 50 ms buffer: this period still steers at 0
    assert sim.x[6] == pytest.approx(0.0, abs=1e-12)
    sim.step(2.0, 0.3)
    assert sim.x[6] == pytest.approx(min(0.3, VP.steer_rate_max * 0.05), abs=1e-6)
