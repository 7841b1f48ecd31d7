"""The reward functions on tables of known completions, with real rollouts on the oval."""

import os
import signal

import pytest

from robotxr1_cli.env.pool import RolloutPool
from robotxr1_cli.env.rollout import RolloutConfig
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.train.rewards import AccuracyReward, DriveReward, FormatReward, ParamReward, completion_text


def conv(text):  # TRL hands conversational completions as lists of messages
    return [{"role": "assistant", "content": text}]


GOOD = "<reasoning>Backwards.</reasoning><answer>new_mpc_params = {'v_min': -2, 'v_max': -1}</answer>"
CRASH = ("<reasoning>Flat out.</reasoning><answer>new_mpc_params = {'v_min': 4.5, 'v_max': 12, 'alat_max': 20, "
         "'track_safety_margin': 0, 'qn': 0, 'qalpha': 0}</answer>")

FORMAT_TABLE = [
    (GOOD, 1.0),                                                    # both tags once
    ("<reasoning>x</reasoning> new_mpc_params = {'qv': 1}", 0.5),   # no answer tag
    ("<reasoning>a</reasoning><reasoning>b</reasoning><answer>x</answer>", 0.5),  # reasoning twice
    ("plain text", 0.0),
]

PARAM_TABLE = [
    (GOOD, 1.0),                                                          # real names only
    ("new_mpc_params = {'q_alpha': 3, 'qv': 2}", 0.75),                   # one near-miss (alias): 0.5
    ("new_mpc_params = {'qv': 2, 'foo': 1}", 0.5),                        # one unknown name: 0
    ("new_mpc_params = {'foo': 1}", 0.0),                                 # nothing usable: no dict extracted
    ("I would rather not.", 0.0),
]


@pytest.mark.parametrize("text, expected", FORMAT_TABLE)
def test_format_reward(text, expected):
    assert FormatReward()([None], [conv(text)]) == [expected]


@pytest.mark.parametrize("text, expected", PARAM_TABLE)
def test_param_reward_with_upstream_name_score(text, expected):
    assert ParamReward()([None], [conv(text)]) == [pytest.approx(expected)]


def test_accuracy_reward_and_decision_format():
    comps = [conv("<answer>Adhering to Human: True</answer>"), conv("Adhering to Human: False"), conv("unsure")]
    assert AccuracyReward()([None] * 3, comps, label=[True, True, False]) == [1.0, 0.0, 0.0]
    full = "<reasoning>r</reasoning><explanation>e</explanation><answer>Adhering to Human: True</answer>"
    assert FormatReward(("reasoning", "explanation", "answer"))([None], [conv(full)]) == [1.0]


def test_completion_text_accepts_both_shapes():
    assert completion_text("abc") == "abc" and completion_text(conv("abc")) == "abc" and completion_text([]) == ""


@pytest.fixture(scope="module")
def pool():
    with RolloutPool(RolloutConfig(track="oval", settle_s=1.0, record_samples=250), 1) as p:
        yield p


def test_drive_reward_well_formed_malformed_and_crash(pool):
    r = DriveReward(pool, floor=-4.0)
    comps = [conv(GOOD), conv("no parameters here"), conv(CRASH), conv(GOOD)]
    out = r([None] * 4, comps, behaviour=["reverse"] * 4, reference=[-1.0] * 4)
    good, malformed, crash, dup = out
    assert good > 0.5  # reversing at -1 m/s removes most of E_R (the 1 s settle leaves the braking in the record)
    assert malformed == -4.0  # an answer with no parameters scores the floor
    assert crash == -4.0  # a wall hit scores the metric's penalty 69: a real outcome, clipped to the floor
    assert dup == good
    st = r.stats
    assert st.rollouts == 3 and st.crashes == 1 and st.unparsed == 1  # baseline + GOOD + CRASH, the duplicate once
    assert [x["crashed"] for x in st.records] == [False, None, True, False]
    assert st.records[2]["error"] == 69.0 and st.records[0]["r_fmt"] == 1.0 and st.records[1]["r_param"] == 0.0
    # the defaults' drive is kept: a second call rolls out only the new parameter set
    r([None], [conv("<answer>new_mpc_params = {'v_min': -1.5, 'v_max': -1}</answer>")], behaviour=["reverse"],
      reference=[-1.0])
    assert r.stats.rollouts == 1


def test_drive_reward_speed_prompt_uses_its_requested_speed(pool):
    r = DriveReward(pool)
    slow = conv("<answer>new_mpc_params = {'v_min': 1.9, 'v_max': 2.0}</answer>")
    out = r([None, None], [slow, slow], behaviour=["speed", "speed"], reference=[2.0, 4.0])
    assert out[0] > 0.8 and out[1] < out[0]  # the same answer is right for 2 m/s, wrong for 4 m/s
    assert r.stats.rollouts == 2  # one drive of the defaults and one of the answer serve both references
    again = r([None], [slow], behaviour=["speed"], reference=[3.0])
    assert r.stats.rollouts == 0 and out[1] < again[0] < out[0]  # the run's cache: deterministic drives are reused


def test_drive_reward_names_an_unknown_smoothness_metric(pool):
    with pytest.raises(BadConfig, match="E_S_imu"):
        DriveReward(pool, smooth="E_Z")


def test_drive_reward_abstains_on_infrastructure_failure():
    with RolloutPool(RolloutConfig(track="oval", settle_s=0.5, record_samples=50), 2) as pool:
        r = DriveReward(pool)
        pool.map([({}, None), ({}, None)])  # workers start on first use
        for pid in pool.pids():
            os.kill(pid, signal.SIGKILL)
        out = r([None, None], [conv(GOOD), conv("garbage")], behaviour=["reverse"] * 2, reference=[-1.0] * 2)
        assert out == [None, -4.0]  # None: TRL leaves it out; the unparseable answer still scores
        assert r.stats.infra_failures == 1 and r.stats.records[0]["rollout_error"].startswith("infrastructure")
        again = r([None], [conv(GOOD)], behaviour=["reverse"], reference=[-1.0])
        assert again[0] is not None and again[0] > 0.3  # fresh workers serve the next batch


SMOOTH = ("<reasoning>Gentle.</reasoning><answer>new_mpc_params = {'qac': 1, 'alat_max': 3, 'a_min': -2, "
          "'v_min': 1, 'v_max': 3.6}</answer>")


def test_drive_reward_on_two_tracks_scores_each_against_its_own_default_drive():
    # the full protocol, two workers: each builds the second track on first use
    with RolloutPool(RolloutConfig(track="circle"), 2) as pool:
        r = DriveReward(pool)
        out = r([None] * 3, [conv(SMOOTH)] * 3, behaviour=["smooth"] * 3, reference=[0.0] * 3,
                track=["circle", "oval", None])
        # Circle's default drive is already steady (E_S about 0.12): the smoothing answer makes it worse there, and
        # better on the oval, whose default brakes and turns (E_S about 1.08)
        assert out[0] < 0 < out[1] and out[2] == out[0]  # no track: the pool's own
        assert r.stats.rollouts == 4  # two default drives and the answer once per track
        base = {x["track"]: x["baseline"] for x in r.stats.records}
        assert 0.05 < base["circle"] < 0.3 < 0.8 < base["oval"] < 1.4
        again = r([None], [conv(SMOOTH)], behaviour=["smooth"], reference=[0.0], track=["oval"])
        assert r.stats.rollouts == 0 and again == [out[1]]
        # the raw IMU (v_x times yaw rate in ay) ranks the same answer above doing nothing on Circle as well,
        # from the same drives (the convention study of docs/training.md)
        imu = DriveReward(pool, smooth="E_S_imu")
        imu.drives = r.drives
        out_imu = imu([None] * 2, [conv(SMOOTH)] * 2, behaviour=["smooth"] * 2, reference=[0.0] * 2,
                      track=["circle", "oval"])
        assert imu.stats.rollouts == 0 and 0.2 < out_imu[0] and 0.3 < out_imu[1]
        assert 3.5 < imu.stats.records[0]["baseline"] < 5.0  # Circle's default: centripetal 4.2 m/s^2
