"""Rollouts on Ray actors: the same results as the local pool, abstention when an actor dies, and the config."""

import os
import signal
import threading
import time

import pytest

from robotxr1_cli.env.pool import RolloutPool
from robotxr1_cli.env.ray_pool import RayRolloutPool, make_pool, rollouts_spec
from robotxr1_cli.env.rollout import RolloutConfig
from robotxr1_cli.errors import BadConfig

JOBS = [({}, None), ({"v_min": 2.0, "v_max": 3.0}, 2.5), ({"qn": 0, "qalpha": 0, "v_min": 5}, None),
        ({"v_min": -2, "v_max": -1}, None)]


def test_rollouts_spec_and_a_clear_error_without_ray(monkeypatch):
    assert rollouts_spec("local") == ("local", None) and rollouts_spec("ray") == ("ray", None)
    assert rollouts_spec("ray:10.0.0.1:6379") == ("ray", "10.0.0.1:6379")
    with pytest.raises(BadConfig, match="unknown --rollouts 'spark'"):
        rollouts_spec("spark")
    import robotxr1_cli.env.ray_pool as rp

    monkeypatch.setattr(rp.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(BadConfig, match=r"--rollouts ray needs Ray: pip install 'robotxr1-cli\[ray\]'"):
        make_pool("ray", RolloutConfig(track="oval"))


@pytest.fixture(scope="module")
def ray_pool():
    pytest.importorskip("ray")
    with RayRolloutPool(RolloutConfig(track="oval", protocol="train"), workers=2) as pool:
        yield pool


def test_ray_actors_give_the_local_pools_results(ray_pool):
    cfg = RolloutConfig(track="oval", protocol="train")
    with RolloutPool(cfg, 1) as local:
        want = local.map(JOBS)
    got = ray_pool.map_safe(JOBS, timeout=300)
    assert [r.metrics for r in got] == [r.metrics for r in want]  # the simulator is deterministic
    assert [r.crashed for r in got] == [False, False, True, False]
    assert ray_pool.map(JOBS[:2], progress=lambda n, t: None)[1].metrics == want[1].metrics


def test_drive_reward_on_ray_equals_local(ray_pool):
    from robotxr1_cli.train.rewards import DriveReward

    completions = [[{"role": "assistant", "content": "<answer>new_mpc_params = {'v_max': 3}</answer>"}],
                   [{"role": "assistant", "content": "<answer>new_mpc_params = {'qn': 0, 'qalpha': 0, 'v_min': 5}</answer>"}]]
    kw = dict(prompts=[[]] * 2, completions=completions, behaviour=["speed", "centerline"], reference=[2.0, 0.0])
    with RolloutPool(RolloutConfig(track="oval", protocol="train"), 1) as local:
        want = DriveReward(local)(**kw)
    assert DriveReward(ray_pool)(**kw) == want and want[1] == -4.0  # the crash scores the floor on both


def test_a_killed_actor_abstains_and_is_replaced(ray_pool):
    pids = ray_pool.pids()
    assert len(set(pids)) == 2 and os.getpid() not in pids
    jobs = [({"v_max": 2.0 + 0.1 * i}, None) for i in range(8)]  # four per actor, a few seconds each
    victim = pids[0]
    threading.Timer(1.0, lambda: os.kill(victim, signal.SIGKILL)).start()
    t = time.perf_counter()
    res = ray_pool.map_safe(jobs, timeout=300)
    assert time.perf_counter() - t < 300
    lost = [i for i, r in enumerate(res) if r is None]
    assert lost and all(i % 2 == 0 for i in lost)  # only the killed actor's jobs abstain, never a made-up score
    assert all(res[i] is not None for i in range(1, 8, 2))
    assert ray_pool.infra_failures == len(lost) and ray_pool.replaced == 1
    again = ray_pool.map_safe(jobs[:4], timeout=300)  # the replacement actor serves the next batch
    assert all(r is not None for r in again) and victim not in ray_pool.pids()


@pytest.mark.slow
def test_grpo_mpc_trains_with_rollouts_on_ray(tiny_dir, tmp_path):
    import json
    import subprocess
    import sys

    pytest.importorskip("ray")
    out = tmp_path / "ray_run"
    r = subprocess.run([sys.executable, "-m", "robotxr1_cli", "grpo-mpc", "--model", str(tiny_dir), "--track", "oval",
                        "--rollouts", "ray", "--workers", "2", "--max-steps", "2", "--eval-steps", "0", "--rag-k", "0",
                        "--num-generations", "2", "--max-completion-length", "24", "--out", str(out)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / "rxr_train.json").read_text())
    assert summary["steps"] == 2 and summary["infra_failures"] == 0 and summary["rollout_workers"] == 2
    recs = [json.loads(x) for x in (out / "completions.jsonl").read_text().splitlines()]
    assert len(recs) == 4 and all(x["r_drive"] is not None for x in recs)  # every answer was driven on an actor
