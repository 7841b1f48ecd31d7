"""The real TRL trainers for a few steps on the tiny model on the CPU, resume after kill -9, and their clear errors."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robotxr1_cli.errors import BadConfig
from robotxr1_cli.train.config import GRPODecisionConfig, GRPOMPCConfig, SFTRunConfig, build_config

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def sft_set(tmp_path_factory, rxr_home):
    from robotxr1_cli.datagen.sft import build_mpc
    from robotxr1_cli.files import write_jsonl
    from robotxr1_cli.sources import OracleParams, shipped_oracle

    rows, _ = build_mpc(OracleParams(shipped_oracle("oval")), per_behaviour=4, rag_k=0)
    path = tmp_path_factory.mktemp("sft") / "mpc.jsonl"
    write_jsonl(path, rows)
    return path


def _rows(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def test_sft_lora_trains_saves_and_merges(tiny_dir, sft_set, tmp_path):
    from robotxr1_cli.llm.backends.hf import HFBackend
    from robotxr1_cli.train.sft import run_sft

    out = tmp_path / "lora"
    cfg = build_config(SFTRunConfig, model=str(tiny_dir), datasets=(str(sft_set),), out=str(out), max_steps=2,
                       save_steps=1, batch_size=4, merge=True, rag_k=0)
    res = run_sft(cfg)
    assert res["steps"] == 2 and res["kind"] == "adapter"
    assert (out / "adapter_config.json").is_file() and (out / "merged" / "model.safetensors").is_file()
    rows = _rows(out / "metrics.jsonl")
    assert [r["step"] for r in rows] == [1, 2] and all(r["loss"] > 0 and "learning_rate" in r for r in rows)
    # the adapter loads on its base, and the merged model stands alone (what rxr quantize takes)
    assert HFBackend(str(tiny_dir), adapter=str(out)).model is not None
    assert (out / "merged" / "rxr_tiny.json").is_file()


def test_sft_full_writes_a_model(tiny_dir, sft_set, tmp_path):
    from robotxr1_cli.train.sft import run_sft

    out = tmp_path / "full"
    res = run_sft(build_config(SFTRunConfig, model=str(tiny_dir), datasets=(str(sft_set),), out=str(out), full=True,
                               max_steps=2, save_steps=5, batch_size=4))
    assert res["kind"] == "model" and (out / "model.safetensors").is_file() and (out / "rxr_tiny.json").is_file()
    info = json.loads((out / "rxr_train.json").read_text())
    assert info["config"]["full"] is True and info["steps"] == 2


def test_grpo_mpc_runs_real_rollouts_and_logs_every_completion(tiny_dir, tmp_path):
    from robotxr1_cli.train.grpo import run_grpo_mpc

    out = tmp_path / "grpo"
    cfg = build_config(GRPOMPCConfig, model=str(tiny_dir), out=str(out), track="oval", eval_track="oval", max_steps=2,
                       save_steps=5, eval_steps=2, num_generations=2, max_completion_length=24, phrasings=3,
                       rag_k=0, workers=2)
    res = run_grpo_mpc(cfg)
    assert res["steps"] == 2 and res["infra_failures"] == 0
    rows = _rows(out / "metrics.jsonl")
    assert [r["step"] for r in rows] == [1, 2]
    for r in rows:
        for k in ("rewards/r_drive/mean", "rewards/r_fmt/mean", "rewards/r_param/mean", "reward", "reward_std",
                  "completion_length", "learning_rate", "step_seconds", "generation_seconds", "rollout_seconds",
                  "update_seconds"):
            assert k in r, k
    assert rows[0]["rollout_seconds"] > 0  # the default baselines at least were driven (then cached)
    comps = _rows(out / "completions.jsonl")
    assert len(comps) == 4 and {c["step"] for c in comps} == {1, 2}
    assert all("r_drive" in c and "params" in c and "changes" in c for c in comps)
    ev = _rows(out / "evals.jsonl")
    assert [e["step"] for e in ev] == [2] and ev[0]["extraction_failures"] + 0 <= 20
    assert "eval/extraction_failures" in rows[1]


def test_grpo_decision_runs_and_reports_test_accuracy(tiny_dir, tmp_path):
    from robotxr1_cli.train.grpo import run_grpo_decision

    out = tmp_path / "dec"
    cfg = build_config(GRPODecisionConfig, model=str(tiny_dir), out=str(out), max_steps=2, save_steps=5, eval_steps=2,
                       num_generations=2, max_completion_length=16, windows=4, eval_windows=2, rag_k=0)
    res = run_grpo_decision(cfg)
    assert res["steps"] == 2 and res["rows"] == 32
    rows = _rows(out / "metrics.jsonl")
    assert "rewards/r_accuracy/mean" in rows[0] and "rewards/r_fmt/mean" in rows[0]
    ev = _rows(out / "evals.jsonl")
    assert ev[0]["cases"] == 16 and 0 <= ev[0]["accuracy_pct"] <= 100


class LengthReward:
    """A reward that always varies within a group, so one step must move the adapter."""

    __name__ = "r_length"

    def __call__(self, prompts, completions, **_):
        return [float(len(c[-1]["content"])) for c in completions]


def test_a_grpo_step_changes_the_adapter(tiny_dir, tmp_path):
    import torch

    from robotxr1_cli.train.data import mpc_prompt_rows
    from robotxr1_cli.train.grpo import _fit
    from robotxr1_cli.train.runtime import check_hardware

    cfg = build_config(GRPOMPCConfig, model=str(tiny_dir), out=str(tmp_path / "g"), max_steps=1, save_steps=5,
                       eval_steps=0, num_generations=4, max_completion_length=16, rag_k=0, warmup_ratio=0.0,
                       learning_rate=1e-2)
    rows = mpc_prompt_rows(2, rag_k=0)
    _, trainer, _ = _fit(cfg, rows, [LengthReward()], check_hardware(cfg), None, None, lambda b: {}, {})
    lora_b = [p for n, p in trainer.model.named_parameters() if "lora_B" in n]
    assert lora_b and any(torch.count_nonzero(p) > 0 for p in lora_b)  # LoRA B starts at zero; the step moved it


def test_kill_9_then_resume_continues_to_max_steps(tiny_dir, tmp_path, rxr_home):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "robotxr1_cli", "grpo-mpc", "--model", str(tiny_dir), "--out", str(out),
           "--track", "oval", "--max-steps", "12", "--save-steps", "1", "--eval-steps", "0", "--num-generations", "2",
           "--max-completion-length", "16", "--rag-k", "0", "--workers", "2"]
    env = {**os.environ, "RXR_HOME": str(rxr_home)}
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and not (out / "checkpoints" / "checkpoint-2" / "trainer_state.json").is_file():
        time.sleep(0.5)
    assert (out / "checkpoints" / "checkpoint-2").is_dir(), "no checkpoint-2 within 300 s"
    time.sleep(1.0)  # let the checkpoint's files land
    os.kill(p.pid, signal.SIGKILL)  # the main process only: its rollout workers must follow it
    p.wait()
    # a kill can land inside a save (CI once caught checkpoint-3 without its trainer_state.json); make sure one does
    last = max(int(d.name.rsplit("-", 1)[1]) for d in (out / "checkpoints").glob("checkpoint-*"))
    cut = out / "checkpoints" / f"checkpoint-{last + 1}"
    cut.mkdir()
    (cut / "adapter_config.json").write_text("{}")
    # without --resume the run refuses to train over the checkpoints
    refused = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert refused.returncode == 1 and "--resume" in refused.stderr
    done = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"removed {cut}" in done.stderr  # and the run saved that step again (the keep limit may rotate it out)
    rows = _rows(out / "metrics.jsonl")
    steps = [r["step"] for r in rows]
    # 12 steps: the killed run cannot finish in the second it is given (with 4 it sometimes did)
    assert steps == list(range(1, 13))[-len(steps):] and steps[-1] == 12 and len(steps) == len(set(steps))
    # resuming a finished run is refused (the trainer would run one step past --max-steps)
    again = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 1 and "already reached --max-steps 12" in " ".join(again.stderr.split())
    lr = {r["step"]: r["learning_rate"] for r in rows}
    assert 0 < lr[4] < lr[3]  # the cosine schedule carried on; a restart would warm up from 0 again
    info = json.loads((out / "rxr_train.json").read_text())
    assert info["steps"] == 12 and 2 <= int(info["resumed_from"].rsplit("-", 1)[1]) < 12


def test_resume_skips_a_checkpoint_whose_save_was_cut_off(tmp_path, caplog):
    from robotxr1_cli.train.runtime import checkpoint_to_resume

    ck = tmp_path / "run" / "checkpoints"
    for step, state in ((2, '{"global_step": 2}'), (10, '{"global_step": 10}'), (11, '{"global_st'), (12, None)):
        d = ck / f"checkpoint-{step}"
        d.mkdir(parents=True)
        (d / "adapter_model.safetensors").write_bytes(b"\0" * 8)
        if state is not None:
            (d / "trainer_state.json").write_text(state)  # 11: killed while writing it; 12: before it
    (ck / "checkpoint-x").mkdir()  # not a step: ignored
    cfg = build_config(GRPOMPCConfig, out=str(tmp_path / "run"), max_steps=20, resume=True)
    with caplog.at_level("WARNING"):
        assert checkpoint_to_resume(cfg) == str(ck / "checkpoint-10")  # by step, not by name: 10 after 2
    assert sorted(d.name for d in ck.iterdir()) == ["checkpoint-10", "checkpoint-2", "checkpoint-x"]
    assert "checkpoint-11" in caplog.text and "checkpoint-12" in caplog.text
    with pytest.raises(BadConfig, match="checkpoint-10 already reached --max-steps 10"):
        checkpoint_to_resume(build_config(GRPOMPCConfig, out=str(tmp_path / "run"), max_steps=10, resume=True))
    with pytest.raises(BadConfig, match="earlier run \\(checkpoint-10\\); pass --resume"):
        checkpoint_to_resume(build_config(GRPOMPCConfig, out=str(tmp_path / "run"), max_steps=20))
    # only cut-off saves: nothing to resume from, and the error names them
    (tmp_path / "cut" / "checkpoints" / "checkpoint-1").mkdir(parents=True)
    with pytest.raises(BadConfig, match="no complete checkpoint .*checkpoint-1 cut off while saving"):
        checkpoint_to_resume(build_config(GRPOMPCConfig, out=str(tmp_path / "cut"), max_steps=20, resume=True))
    with pytest.raises(BadConfig, match="earlier run \\(checkpoint-1\\)"):
        checkpoint_to_resume(build_config(GRPOMPCConfig, out=str(tmp_path / "cut"), max_steps=20))


def test_config_file_flags_and_unknown_keys(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("max_steps: 7\nlearning_rate: 0.001\ntrack: oval\n")
    cfg = build_config(GRPOMPCConfig, f, max_steps=9)
    assert (cfg.max_steps, cfg.learning_rate, cfg.track, cfg.num_generations) == (9, 0.001, "oval", 4)
    assert (cfg.lora_r, cfg.lora_alpha, cfg.max_grad_norm, cfg.lr_scheduler) == (64, 64, 0.1, "cosine")  # the paper's
    f.write_text("max_stpes: 7\n")
    with pytest.raises(BadConfig, match="unknown keys \\['max_stpes'\\]"):
        build_config(GRPOMPCConfig, f)
    with pytest.raises(BadConfig, match="at least 2 generations"):
        build_config(GRPODecisionConfig, num_generations=1)
    with pytest.raises(BadConfig, match="--dataset"):
        build_config(SFTRunConfig)


def test_several_training_tracks_and_their_errors():
    from robotxr1_cli.errors import TrackNotFound
    from robotxr1_cli.train.data import mpc_prompt_rows

    assert build_config(GRPOMPCConfig, track="circle, oval").tracks == ("circle", "oval")
    with pytest.raises(BadConfig, match="distinct"):
        build_config(GRPOMPCConfig, track="circle,circle")
    with pytest.raises(TrackNotFound, match="track 'nowhere' not found"):
        build_config(GRPOMPCConfig, track="circle,nowhere")
    one = mpc_prompt_rows(2, seed=0, rag_k=0)
    two = mpc_prompt_rows(2, seed=0, rag_k=0, tracks=("circle", "oval"))
    assert {r["track"] for r in one} == {"circle"} and len(two) == 2 * len(one)
    assert [r["instruction"] for r in two if r["track"] == "oval"] == [r["instruction"] for r in one]


def test_tiny_defaults_apply_only_where_nothing_was_given(tiny_dir):
    cfg = build_config(SFTRunConfig, model=str(tiny_dir), datasets=("x.jsonl",), max_steps=5)
    assert cfg.max_steps == 5 and cfg.learning_rate == 1e-3  # the flag wins; the tiny default fills the rest
    paper = build_config(SFTRunConfig, model="qwen2.5-3b", datasets=("x.jsonl",))
    assert (paper.max_steps, paper.learning_rate, paper.batch_size, paper.grad_accum) == (150, 2e-4, 2, 4)


@pytest.mark.parametrize("flags, match", [
    ({"load_in_4bit": True}, "--load-in-4bit needs a CUDA GPU"),
    ({"vllm": "colocate"}, "--vllm colocate needs a CUDA GPU"),
    ({"vllm": "server:http://gpu2:8000"}, "--vllm server:http://gpu2:8000 needs a CUDA GPU"),
    ({"device": "cuda"}, "no CUDA device"),
])
def test_what_this_machine_lacks_is_a_clear_error(flags, match):
    import torch

    from robotxr1_cli.train.runtime import check_hardware

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(BadConfig, match=match):
        check_hardware(build_config(GRPOMPCConfig, **flags))


def test_hub_model_offline_is_a_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "robotxr1_cli", "grpo-decision", "--model", "qwen2.5-3b", "--out",
                        str(tmp_path / "x"), "--max-steps", "1"], env={**os.environ, "HF_HUB_OFFLINE": "1"},
                       capture_output=True, text=True)
    err = " ".join(r.stderr.split())
    assert r.returncode == 1 and "could not load 'Qwen/Qwen2.5-3B-Instruct'" in err and "rxr init-tiny" in err
    assert "Traceback" not in r.stderr


def test_vllm_modes_map_to_trls_fields_and_bad_ones_fail_before_any_model():
    from robotxr1_cli.train.config import vllm_mode

    assert vllm_mode(None) is None and vllm_mode("colocate") == ("colocate", None)
    assert vllm_mode("server") == ("server", None) and vllm_mode("server:http://gpu2:8000") == ("server", "http://gpu2:8000")
    with pytest.raises(BadConfig, match="unknown --vllm 'fast'; use colocate, server or server:URL"):
        build_config(GRPOMPCConfig, vllm="fast")
    with pytest.raises(BadConfig, match="needs an http"):
        build_config(GRPODecisionConfig, vllm="server:gpu2:8000")
    import torch

    if torch.cuda.is_available():
        return  # the CPU-only error below needs a machine without CUDA
    r = subprocess.run([sys.executable, "-m", "robotxr1_cli", "grpo-mpc", "--model", "qwen2.5-3b", "--vllm", "colocate",
                        "--out", "/nonexistent/never"], capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    # one error line, before any model is looked up (offline, qwen2.5-3b would fail with another message)
    assert r.returncode == 1 and r.stderr.count("error:") == 1
    assert r.stderr.strip().splitlines()[-1].startswith("error: --vllm colocate needs a CUDA GPU")


def test_default_rollout_workers_share_the_cores_between_local_ranks(monkeypatch):
    from robotxr1_cli.env.pool import default_workers

    cores = os.cpu_count() or 1
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    assert default_workers() == cores
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")
    assert default_workers() == max(1, cores // 2)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", str(4 * cores))
    assert default_workers() == 1  # never none


@pytest.mark.slow
def test_grpo_mpc_runs_as_two_processes_under_accelerate_launch(tiny_dir, tmp_path):
    """accelerate launch --num_processes 2 on this CPU (gloo): both ranks train, log, and share the cores."""
    accelerate = Path(sys.executable).with_name("accelerate")
    out = tmp_path / "two"
    cmd = [str(accelerate), "launch", "--multi_gpu", "--num_processes", "2", "--num_machines", "1",
           "--mixed_precision", "no", "--dynamo_backend", "no", "-m", "robotxr1_cli", "grpo-mpc",
           "--model", str(tiny_dir), "--track", "oval", "--max-steps", "2", "--eval-steps", "0", "--rag-k", "0",
           "--num-generations", "2", "--max-completion-length", "24", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-3000:]
    ranks = [json.loads((out / "ranks" / f"{k}.json").read_text()) for k in (0, 1)]
    assert [x["world_size"] for x in ranks] == [2, 2] and [x["steps"] for x in ranks] == [2, 2]
    assert sum(x["rollout_workers"] for x in ranks) <= (os.cpu_count() or 1)  # two ranks, never more workers than cores
    for name in ("metrics.jsonl", "metrics.rank1.jsonl"):  # both ranks log every step
        assert [json.loads(x)["step"] for x in (out / name).read_text().splitlines()] == [1, 2], name
    for name in ("completions.jsonl", "completions.rank1.jsonl"):  # each rank scored its own shard of answers
        recs = [json.loads(x) for x in (out / name).read_text().splitlines()]
        assert recs and {x["step"] for x in recs} == {1, 2}, name
    summary = json.loads((out / "rxr_train.json").read_text())
    assert summary["world_size"] == 2 and summary["rank"] == 0 and (out / "adapter_config.json").is_file()


def test_a_trainer_keeps_its_newest_checkpoints_or_every_one_when_told(tmp_path):
    from robotxr1_cli.train.runtime import common_args

    cfg = SFTRunConfig(out=str(tmp_path / "run"), datasets=("x.jsonl",))
    assert common_args(cfg, "cpu")["save_total_limit"] == 3
    every = SFTRunConfig(out=str(tmp_path / "run"), datasets=("x.jsonl",), keep_checkpoints=0)
    assert common_args(every, "cpu")["save_total_limit"] is None  # rxr tiny-judge judges each checkpoint
    with pytest.raises(BadConfig, match="keep_checkpoints"):
        SFTRunConfig(out=str(tmp_path / "run"), datasets=("x.jsonl",), keep_checkpoints=-1).check()


def test_activation_checkpointing_is_off_on_a_cpu_unless_asked_and_changes_no_number(tiny_dir, sft_set, tmp_path):
    from robotxr1_cli.train.runtime import common_args
    from robotxr1_cli.train.sft import run_sft

    cfg = SFTRunConfig(out=str(tmp_path / "run"), datasets=("x.jsonl",))
    assert common_args(cfg, "cpu")["activation_checkpointing"] is False
    assert common_args(cfg, "cuda")["activation_checkpointing"] is True  # TRL's default where memory is short
    losses = {}
    for on in (False, True):
        out = tmp_path / f"ckpt-{on}"
        run = build_config(SFTRunConfig, model=str(tiny_dir), datasets=(str(sft_set),), out=str(out), max_steps=2,
                           save_steps=100, batch_size=2, rag_k=0, gradient_checkpointing=on, seed=3)
        assert common_args(run, "cpu")["activation_checkpointing"] is on
        run_sft(run)
        losses[on] = [r["loss"] for r in _rows(out / "metrics.jsonl")]
    assert len(losses[True]) == 2 and losses[True] == pytest.approx(losses[False], rel=1e-5)


_FAULTS = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from robotxr1_cli.train.runtime import keep_freed_memory
    assert keep_freed_memory()
faults = []
for n in [8_000_000] * 6 + [320_000_000] * 2:  # 64 MB, above glibc's largest mmap threshold (32 MiB); then 2.56 GB,
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt  # above the largest trim threshold an int can set
    block = np.ones(n)
    del block
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(sum(faults[1:6]), faults[7])
"""


@pytest.mark.skipif(not sys.platform.startswith("linux") or __import__("platform").libc_ver()[0] != "glibc",
                    reason="glibc's mallopt")
def test_keep_freed_memory_stops_page_faulting_large_blocks_in_again():
    """A CPU trainer's big blocks (logits and their gradients) come back from malloc's heap after the first step:
    five more 64 MB blocks fault almost no page in, where glibc's default maps and faults in each one afresh."""
    env = {k: v for k, v in os.environ.items()  # the allocator as glibc sets it up by default
           if not k.startswith("MALLOC_") and k not in ("GLIBC_TUNABLES", "LD_PRELOAD", "RXR_MALLOC")}
    run = lambda mode: [int(x) for x in subprocess.run([sys.executable, "-c", _FAULTS, mode], capture_output=True,
                                                       text=True, check=True, env=env).stdout.split()]
    (default, default_big), (kept, kept_big) = run("system"), run("keep")
    assert default >= 5 * 30  # each block (61 MiB) faulted in again: 30 huge pages at the least (numpy asks for them)
    assert kept < default / 20
    assert default_big >= 1220 and kept_big < default_big / 20  # the big block's second time: 1,220 huge pages
