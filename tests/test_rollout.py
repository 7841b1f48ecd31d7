import numpy as np
import pytest

from robotxr1_cli.env.pool import rollout_many
from robotxr1_cli.env.rollout import Roller, RolloutConfig
from robotxr1_cli.env.sim.simulator import COL
from robotxr1_cli.eval.bench import random_params

# the paper's default-MPC errors on the Grand Tour
PAPER = {"E_C": 0.679, "E_R": 5.439, "E_V": {3.5: 1.362, 2.2: 2.417, 1.25: 3.301, 2.9: 1.808, 4.5: 1.045}}


def test_default_baseline_fidelity(gt_roller, grand_tour):
    from robotxr1_cli.env.metrics import metrics

    res = gt_roller.run({}, keep_trace=True)
    assert not res.crashed and res.solver_failures == 0
    assert res.trace[-1, COL["laps"]] - res.trace[0, COL["laps"]] > 1.0  # laps the track in the 20 s record
    m = metrics(res.trace, grand_tour)
    assert m["E_C"] == pytest.approx(PAPER["E_C"], rel=0.25)
    assert m["E_R"] == pytest.approx(PAPER["E_R"], rel=0.25)
    ev = {v: metrics(res.trace, grand_tour, v)["E_V"] for v in PAPER["E_V"]}
    assert np.mean(list(ev.values())) == pytest.approx(np.mean(list(PAPER["E_V"].values())), rel=0.25)
    for v in PAPER["E_V"]:
        assert ev[v] == pytest.approx(PAPER["E_V"][v], rel=0.25)
    # the paper's five E_V follow from a speed distribution of 4.38 +- 1.04 m/s
    vs = res.trace[:, COL["s_speed"]]
    assert np.mean(vs) == pytest.approx(4.38, rel=0.1) and np.std(vs) == pytest.approx(1.04, rel=0.2)


def test_default_baseline_fidelity_on_circle(circle):
    from robotxr1_cli.env.metrics import metrics

    res = Roller(RolloutConfig(track="circle"), track=circle).run({}, keep_trace=True)
    assert not res.crashed and res.trace[-1, COL["laps"]] > 3
    m = metrics(res.trace, circle, 1.83)
    assert m["E_C"] == pytest.approx(1.23, rel=0.25)
    assert m["E_V"] == pytest.approx(2.1, rel=0.25)
    assert m["E_R"] == pytest.approx(4.93, rel=0.25)


@pytest.mark.parametrize("track, paper", [
    ("grand_tour", {"E_C": 0.679, "E_V": 1.987, "E_R": 5.439}),  # the paper's default row on B'
    ("circle", {"E_C": 1.23, "E_V": 2.1, "E_R": 4.93}),  # and on B
])
def test_paper_protocol_default_errors_are_the_papers(track, paper):
    """Standstill at the raceline's first point, the second lap scored, reverse over 50 s: within 10 % of the paper."""
    from robotxr1_cli.env.behaviours import set_for_track
    from robotxr1_cli.env.metrics import prompt_error

    roller = Roller(RolloutConfig(track=track, protocol="paper"))
    res = roller.run({}, keep_trace=True)
    assert res.protocol == "paper" and res.contacts == 0 and res.laps >= 2.0
    a, b = res.windows["lap"]
    laps = res.trace[a:b, COL["laps"]]
    assert 0 < a < b and laps.min() >= 1.0 and laps.max() < 2.0  # exactly the second lap
    assert res.trace[0, COL["s_speed"]] < 0.5  # from standstill
    assert res.windows["reverse"] == (0, 2500)  # 50 s at 50 Hz
    prompts = set_for_track(track)
    for metric, want in paper.items():
        got = np.mean([prompt_error(res, p, roller.track) for p in prompts if p.metric == metric])
        assert got == pytest.approx(want, rel=0.10), metric


def test_paper_protocol_drives_on_after_a_wall_contact_and_scores_no_penalty(gt_roller):
    """A contact halts the car (the F1TENTH rule) and the drive goes on; the training protocol ends it with 69."""
    wall = {"track_safety_margin": 0.6}  # hits the Grand Tour's wall on both protocols
    paper = Roller(RolloutConfig(track="grand_tour", protocol="paper")).run(wall, keep_trace=True)
    train = gt_roller.run(wall)
    assert train.crashed and train.metrics["E_C"] == 69.0 and train.contacts == 1
    assert paper.contacts >= 1 and paper.contact_s > 0 and paper.crashed  # crashed: touched a wall at least once
    assert paper.trace[-1, COL["t"]] >= 50.0  # it kept simulating after the contact
    stood = paper.trace[paper.trace[:, COL["collision"]] == 1.0]
    assert len(stood) and np.all(stood[:, COL["s_speed"]] == 0.0)


def test_an_unknown_protocol_is_a_clear_error():
    from robotxr1_cli.errors import BadConfig

    with pytest.raises(BadConfig, match="unknown protocol 'lap'"):
        RolloutConfig(protocol="lap")


def test_reverse_drives_backwards_at_minus_one(gt_roller):
    res = gt_roller.run({"v_min": -2, "v_max": -1}, keep_trace=True)
    assert not res.crashed
    assert np.mean(res.trace[:, COL["s_speed"]]) == pytest.approx(-1.0, abs=0.05)
    assert res.metrics["E_R"] < 0.05


def test_same_seed_same_metrics(oval):
    cfg = RolloutConfig(track="oval", settle_s=1.0, record_samples=200)
    a = Roller(cfg).run({"qn": 5})
    b = Roller(cfg).run({"qn": 5})
    assert a.metrics == b.metrics


@pytest.mark.slow
def test_random_parameters_always_give_finite_metrics(grand_tour):
    rng = np.random.default_rng(42)
    jobs = [(random_params(rng), 2.0) for _ in range(24)]
    # include the corners of the ranges
    jobs += [({"v_min": 5, "v_max": -1}, 2.0), ({"alat_max": 0, "a_min": 0, "a_max": 0}, 2.0),
             ({"qv": 0, "qn": 0, "qalpha": 0, "qac": 0, "qddelta": 0}, 2.0), ({"v_max": 10, "v_min": 5, "alat_max": 20, "track_safety_margin": 0}, 2.0)]
    res = rollout_many(RolloutConfig(track="grand_tour"), jobs, workers=2)
    assert len(res) == len(jobs)
    for r in res:
        assert all(np.isfinite(v) for v in r.metrics.values())
        assert r.crashed or r.metrics["E_C"] < 5


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_workers_exit_when_their_parent_is_killed(tmp_path, kill_owner_and_check_workers):

    script = (
        "import sys, time\n"
        "from robotxr1_cli.env.rollout import RolloutConfig\nfrom robotxr1_cli.env.pool import RolloutPool\n"
        "pool = RolloutPool(RolloutConfig(track='oval', settle_s=0.5, record_samples=50), 2).__enter__()\n"
        "pool.map([({}, None), ({}, None)])\n"
        "print(' '.join(map(str, pool.pids())), flush=True)\n"
        "time.sleep(120)\n"
    )
    kill_owner_and_check_workers(script)


def test_map_safe_turns_a_dead_worker_into_none_and_recovers():
    import os
    import signal

    from robotxr1_cli.env.pool import RolloutPool

    cfg = RolloutConfig(track="oval", settle_s=0.5, record_samples=50)
    with RolloutPool(cfg, 2) as pool:
        first = pool.map_safe([({}, None)])
        assert first[0] is not None and not first[0].crashed
        for pid in pool.pids():
            os.kill(pid, signal.SIGKILL)
        res = pool.map_safe([({}, None), ({"qn": 5}, None)])
        assert res == [None, None] and pool.infra_failures == 2
        again = pool.map_safe([({}, None)])  # fresh workers answer the next batch
        assert again[0] is not None and again[0].metrics == first[0].metrics


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_workers_started_after_torch_use_forkserver_and_still_die_with_the_parent(kill_owner_and_check_workers):

    script = (
        "import sys, time, torch\n"  # torch's thread pools are up: the pool must not fork this process
        "torch.ones(64, 64) @ torch.ones(64, 64)\n"
        "from robotxr1_cli.env.rollout import RolloutConfig\nfrom robotxr1_cli.env.pool import RolloutPool, process_context\n"
        "assert process_context().get_start_method() == 'forkserver'\n"
        "pool = RolloutPool(RolloutConfig(track='oval', settle_s=0.5, record_samples=50), 2).__enter__()\n"
        "r = pool.map([({}, None), ({'qn': 5}, None)])\n"
        "assert not r[0].crashed\n"
        "print(' '.join(map(str, pool.pids())), flush=True)\n"
        "time.sleep(120)\n"
    )
    kill_owner_and_check_workers(script)


def test_workers_of_a_forkserver_started_earlier_see_the_owners_current_rxr_home(tmp_path):
    """The forkserver keeps the environment of the moment it started; a track written later under a new RXR_HOME
    must still be found by the rollout and twin workers (CI once failed on exactly this)."""
    import subprocess
    import sys

    script = (
        "import os, torch\n"
        "from robotxr1_cli.env.pool import rollout_many, process_context\n"
        "from robotxr1_cli.env.rollout import RolloutConfig\n"
        "from robotxr1_cli.env.twin import check_from_start\n"
        "from robotxr1_cli.env.families import ensure\n"
        "assert process_context().get_start_method() == 'forkserver'\n"
        f"os.environ['RXR_HOME'] = {str(tmp_path / 'a')!r}\n"
        "cfg = RolloutConfig(track='oval', settle_s=0.5, record_samples=50)\n"
        "rollout_many(cfg, [({}, None), ({'qn': 5}, None)], workers=2)\n"  # the forkserver starts here
        f"os.environ['RXR_HOME'] = {str(tmp_path / 'b')!r}\n"
        "ensure(['sweepers-0'])\n"
        "r = rollout_many(RolloutConfig(track='sweepers-0'), [({}, None), ({'qn': 5}, None)], workers=2)\n"
        "v = check_from_start(RolloutConfig(track='sweepers-0'), [({'v_max': 4}, False), ({'v_max': 5}, False)], workers=2)\n"
        "print('ok', [x.crashed for x in r], [x.ok for x in v])\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "ok [False, False] [True, True]" in out.stdout
