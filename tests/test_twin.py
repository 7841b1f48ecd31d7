"""The digital twin: snapshots continue exactly, and its verdicts on answers known to be good or bad."""

import numpy as np
import pytest

from robotxr1_cli.env.rollout import drive, make_mpc, start_mpc
from robotxr1_cli.env.sim.simulator import Simulator
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.env.twin import DigitalTwin


@pytest.fixture(scope="module")
def grand_tour():
    return load_track("grand_tour")


@pytest.fixture(scope="module")
def car(grand_tour):
    """A car that has driven 5 s on the default parameters from the straightest stretch."""
    sim = Simulator(grand_tour)
    mpc = make_mpc(grand_tour, sim.vp)
    s0 = grand_tour.straight_start()
    sim.reset(s=s0, v=float(grand_tour.vref_at(s0)))
    start_mpc(mpc, sim.frenet_state(), {})
    drive(sim, mpc, 100)
    return sim, mpc


def test_a_restored_snapshot_drives_on_exactly_as_the_original(grand_tour, car):
    sim, mpc = car
    snap_car, snap_mpc = sim.snapshot(), mpc.snapshot()
    other_sim = Simulator(grand_tour)
    other_mpc = make_mpc(grand_tour, other_sim.vp)
    other_sim.restore(snap_car)
    other_mpc.restore(snap_mpc)
    a_sim, a_mpc = Simulator(grand_tour), make_mpc(grand_tour, other_sim.vp)
    a_sim.restore(snap_car)
    a_mpc.restore(snap_mpc)
    drive(a_sim, a_mpc, 60)
    drive(other_sim, other_mpc, 60)
    assert np.array_equal(a_sim.x, other_sim.x) and a_sim.progress == other_sim.progress
    assert a_sim.time == pytest.approx(sim.time + 3.0)
    assert not np.array_equal(a_sim.x, sim.x)  # and they really moved on from the snapshot
    assert a_mpc.X is not mpc.X and not np.shares_memory(a_mpc.X, mpc.X)


def test_twin_verdicts(grand_tour, car):
    sim, mpc = car
    x_before, t_before, plan_before = sim.x.copy(), sim.time, mpc.X.copy()
    twin = DigitalTwin(grand_tour)
    ok = twin.check_from(sim, mpc, {})
    to_the_end_of_the_next_lap = (grand_tour.length - float(grand_tour.wrap(sim.s))) + grand_tour.length
    assert ok.ok and ok.kind == "ok" and ok.check_s > 0
    assert ok.driven_m == pytest.approx(to_the_end_of_the_next_lap, abs=1.0) or ok.driven_s == pytest.approx(30.0)
    bad = twin.check_from(sim, mpc, {"qn": 0, "qalpha": 0, "v_min": 5})
    assert not bad.ok and bad.kind == "contact" and bad.wall in ("left wall", "right wall")
    assert 0 < bad.ahead_s < ok.driven_s and bad.speed > 2 and f"s = {bad.s:.1f} m" in bad.reason
    fwd = twin.check_from(sim, mpc, {"a_max": 20, "v_min": 1, "v_max": 12}, True)
    assert not fwd.ok and fwd.kind == "forward"
    assert twin.check_from(sim, mpc, {"a_max": 20, "v_min": 1, "v_max": 12}).ok  # fine when nobody asked to reverse
    back = twin.check_from(sim, mpc, {"v_min": -2, "v_max": -1}, True)
    assert back.ok and back.driven_m < 0 and back.driven_s == pytest.approx(30.0)  # reversing the whole horizon
    # the live car and its MPC are untouched by all of this
    assert np.array_equal(sim.x, x_before) and sim.time == t_before and np.array_equal(mpc.X, plan_before)


def test_forward_instructions_reject_driving_backwards_and_standing_still(grand_tour, car):
    from robotxr1_cli.env.twin import Intent, TwinConfig, pace_needed

    sim, mpc = car
    twin = DigitalTwin(grand_tour)
    forward = Intent("forward")
    back = twin.check_from(sim, mpc, {"v_min": -2, "v_max": -1}, forward)
    assert not back.ok and back.kind == "backward" and "backwards" in back.reason and back.driven_m < -2
    assert back.driven_s < 30.0  # given up as soon as the car is 2 m behind
    assert twin.check_from(sim, mpc, {"v_min": -2, "v_max": -1}).ok  # nothing asked: only safety counts
    still = twin.check_from(sim, mpc, {"v_min": 0.0, "v_max": 0.0}, forward)
    assert not still.ok and still.kind == "stall" and still.driven_s == pytest.approx(30.0)
    assert still.driven_m / still.driven_s < 0.25 and "barely moves" in still.reason
    assert twin.check_from(sim, mpc, {"v_min": 0.0, "v_max": 0.0}).ok
    assert twin.check_from(sim, mpc, {}, forward).ok  # the default drives on
    # a slow answer is fine where the instruction asks for that speed: half of it is enough
    creep = {"v_min": 0.05, "v_max": 0.05}
    slow = twin.check_from(sim, mpc, creep, Intent("forward", 0.1))
    assert slow.ok and 0.05 <= slow.driven_m / slow.driven_s < TwinConfig().min_speed
    assert twin.check_from(sim, mpc, creep, forward).kind == "stall"
    assert pace_needed(Intent("forward", 4.0), TwinConfig()) == TwinConfig().min_speed == 0.25
    assert pace_needed(Intent("forward", 0.1), TwinConfig()) == 0.05 and pace_needed(Intent("reverse"), TwinConfig()) == 0
    off = DigitalTwin(grand_tour, TwinConfig(min_speed=0.0)).check_from(sim, mpc, {"v_min": 0.0, "v_max": 0.0}, forward)
    assert off.ok  # 0 turns the stall rule off


@pytest.mark.parametrize("text, goal, speed", [
    ("Stop the car", "any", None), ("Don't move", "any", None), ("Park it, then stand still", "any", None),
    ("Reverse the vehicle", "reverse", None), ("Drive the car backwards", "reverse", None),
    ("Drive at 2.5 m/s", "forward", 2.5), ("Follow the centerline", "forward", None),
    ("Drive smoothly", "forward", None), ("Sing me a song", "any", None), ("Don\u2019t move", "any", None),
    ("Set the speed to 0 m/s", "any", None), ("Drive at -1 m/s", "reverse", None),
    # a retry's note from the twin is not the instruction: only the first line counts
    ("Drive on the centerline\n(A simulation check rejected your last answer {'v_max': -1}: the car drives backwards "
     "and would stop. Give parameters that avoid this.)", "forward", None),
])
def test_an_instructions_intent_from_its_words(text, goal, speed):
    from robotxr1_cli.env.twin import Intent, as_intent, intent_of_instruction

    assert intent_of_instruction(text) == Intent(goal, speed)
    assert as_intent(True) == Intent("reverse") and as_intent(None) == as_intent(False) == Intent()
