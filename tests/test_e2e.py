"""Every subcommand end to end, through the installed ``rxr`` entry point, chained the way a user runs them.

Each test says which subcommands it covers (``@covers("...")``) and must really run them: the
``rxr`` fixture records what was invoked and the test fails if a covered command never ran.
``test_every_subcommand_has_an_end_to_end_test`` walks the typer app, so a new subcommand without
a test here fails the suite.

The chain runs from a fresh ``$RXR_HOME`` in a folder outside the checkout. Tests of one chain share
an xdist group (``make test`` distributes with ``--dist loadgroup``) so each artefact is built once,
in order, on one worker.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import typer
import typer.core
import yaml

from robotxr1_cli.cli import app

RXR = Path(sys.executable).with_name("rxr")  # the console script pyproject installs: the real entry point
REPO = Path(__file__).resolve().parents[1]
COVERED: dict[str, str] = {}  # subcommand path -> the test that runs it


def covers(*paths: str):
    """Declare the subcommands a test runs (checked at run time by the ``rxr`` fixture)."""

    def mark(fn):
        for p in paths:
            COVERED.setdefault(p, fn.__name__)
        return pytest.mark.covers(*paths)(fn)

    return mark


def command_paths(cmd, prefix: tuple[str, ...] = ()) -> set[str]:
    """Every leaf subcommand of the app, as 'group sub' strings."""
    if isinstance(cmd, typer.core.TyperGroup):
        return set().union(*(command_paths(c, prefix + (n,)) for n, c in cmd.commands.items()))
    return {" ".join(prefix)}


def test_every_subcommand_has_an_end_to_end_test():
    listed = command_paths(typer.main.get_command(app))
    assert "tracks list" in listed and "eval-control" in listed  # the walk sees groups and plain commands
    missing, stale = sorted(listed - set(COVERED)), sorted(set(COVERED) - listed)
    assert not missing, f"subcommands without an end-to-end test in tests/test_e2e.py: {missing}"
    assert not stale, f"tests/test_e2e.py covers subcommands the app no longer has: {stale}"


# ------------------------------------------------------------------ harness


class Rxr:
    """Runs ``rxr ARGS`` in a subprocess in the user's folder, with the chain's own $RXR_HOME."""

    def __init__(self, cwd: Path, home: Path):
        self.cwd, self.home, self.ran = cwd, home, []

    def env(self) -> dict:
        return {**os.environ, "RXR_HOME": str(self.home), "PYTHONUNBUFFERED": "1", "COLUMNS": "200",
                "HF_HUB_OFFLINE": "1"}

    def path_of(self, args) -> str:
        first = args[0]
        return f"{first} {args[1]}" if first in ("tracks", "bench") else first

    def __call__(self, *args, ok: bool = True, timeout: float = 900) -> subprocess.CompletedProcess:
        args = [str(a) for a in args]
        p = subprocess.run([str(RXR), *args], cwd=self.cwd, env=self.env(), capture_output=True, text=True,
                           timeout=timeout)
        if ok:
            assert p.returncode == 0, f"rxr {' '.join(args)} exited {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
            self.ran.append(self.path_of(args))
        return p

    def popen(self, *args, sigint_ignored: bool = False) -> subprocess.Popen:
        """``sigint_ignored``: start it as a shell's background job starts, with SIGINT ignored (inherited)."""
        args = [str(a) for a in args]
        self.ran.append(self.path_of(args))

        def ignore_sigint():
            signal.signal(signal.SIGINT, signal.SIG_IGN)

        return subprocess.Popen([str(RXR), *args], cwd=self.cwd, env=self.env(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, preexec_fn=ignore_sigint if sigint_ignored else None)


@pytest.fixture(scope="module")
def user(tmp_path_factory) -> Path:
    """The user's working folder: outside the checkout, so nothing resolves against the repository by accident."""
    return tmp_path_factory.mktemp("user")


@pytest.fixture(scope="module")
def rxr_session(user) -> Rxr:
    home = user / "rxr_home"
    assert not home.exists()
    return Rxr(user, home)


@pytest.fixture
def rxr(rxr_session, request):
    start = len(rxr_session.ran)
    yield rxr_session
    mark = request.node.get_closest_marker("covers")
    ran = set(rxr_session.ran[start:])
    if mark:
        not_run = [p for p in mark.args if p not in ran]
        assert not not_run, f"{request.node.name} claims to cover {not_run} but never ran them successfully"


def ask_server(p: subprocess.Popen, name: str, max_tokens: int) -> dict:
    """Wait for `rxr serve` (started with --port 0) to print its address, then ask it for one chat completion."""
    line, deadline = "", time.time() + 300
    while "serving" not in line and time.time() < deadline:
        line = p.stdout.readline()
        assert line or p.poll() is None, p.stderr.read()
    url = line.split("http://", 1)[1].split()[0].rstrip(",")
    body = json.dumps({"model": name, "max_tokens": max_tokens,
                       "messages": [{"role": "user", "content": "Drive at 2 m/s"}]}).encode()
    req = urllib.request.Request(f"http://{url}/chat/completions", body, {"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=120) as resp:
        return json.loads(resp.read())


def jsonl(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


pytestmark = pytest.mark.skipif(not RXR.is_file(), reason=f"no rxr console script beside {sys.executable}")


# ------------------------------------------------------------ tracks, driving, oracle, benches (no model)

ENV = pytest.mark.xdist_group("e2e-env")


@ENV
@covers("tracks generate", "tracks import", "tracks list", "tracks show")
def test_tracks_generate_import_list_show(rxr, user):
    r = rxr("tracks", "generate", "--name", "hairpin", "--straight", "5", "--radius", "2.5", "--width", "2.4",
            "--out", user / "made")
    wp = user / "made" / "hairpin" / "global_waypoints.json"
    assert wp.is_file() and "hairpin" in r.stdout
    r = rxr("tracks", "import", wp, "--name", "mine")  # into the fresh $RXR_HOME/tracks
    assert "drives at speed scaling 0.5" in r.stdout  # no speed_scaling.yaml beside it: the race stack's default
    assert (rxr.home / "tracks" / "mine" / "global_waypoints.json").is_file()
    r = rxr("tracks", "list")
    assert "mine" in r.stdout and "oval" in r.stdout and "grand_tour" in r.stdout
    r = rxr("tracks", "show", "mine", "--plot", user / "mine.png")
    assert "raceline_m" in r.stdout
    assert (user / "mine.png").read_bytes()[:4] == b"\x89PNG"
    bad = rxr("tracks", "show", "nowhere", ok=False)
    assert bad.returncode == 1 and "rxr tracks import" in bad.stderr
    r = rxr("tracks", "generate", "--family", "chicanes", "--count", "2", "--start", "7", "--plot", user / "fam")
    assert "chicanes-7" in r.stdout and "family:chicanes:2:7" in r.stdout
    assert (rxr.home / "tracks" / "chicanes-8" / "global_waypoints.json").is_file()
    assert (user / "fam" / "chicanes-8.png").read_bytes()[:4] == b"\x89PNG"
    bad = rxr("tracks", "generate", "--family", "nope", ok=False)
    assert bad.returncode == 1 and "unknown track family 'nope'" in bad.stderr
    bad = rxr("tracks", "generate", "--family", "mixed", "--width", "3", ok=False)
    assert bad.returncode == 1 and "--width shape an oval" in bad.stderr


@ENV
@covers("eval-control")
def test_eval_control_default_and_params_on_an_imported_track(rxr, user):
    params = user / "params.json"
    params.write_text(json.dumps({"speed": {"v_min": "ref-1", "v_max": "ref"}, "reverse": {"v_min": -2, "v_max": -1}}))
    for model, name in (("default", "default"), (f"params:{params}", "params")):
        js = user / f"eval_{name}.json"
        rxr("eval-control", "--model", model, "--track", "mine", "--json", js, "--csv", user / f"eval_{name}.csv")
        rep = json.loads(js.read_text())
        assert rep["track"] == "mine" and set(rep["behaviours"]) == {"centerline", "speed", "reverse", "smooth"}
        imp = rep["behaviours"]["reverse"]["improvement_pct"]
        assert (abs(imp) < 1e-9) if name == "default" else imp > 50  # default against itself; a real reverse set


@ENV
@covers("oracle")
def test_oracle_with_a_tiny_budget_feeds_the_oracle_model(rxr, user):
    cache = user / "oracle_oval.json"
    r = rxr("oracle", "--track", "oval", "--behaviour", "reverse", "--max-rollouts", "8", "--workers", "1", "--output", cache)
    res = json.loads(cache.read_text())
    rev = res["behaviours"]["reverse"]
    assert rev["error"] <= rev["baseline"] and "reverse" in r.stdout
    js = user / "eval_oracle.json"
    rxr("eval-control", "--model", f"oracle:{cache}", "--track", "oval", "--json", js)
    assert json.loads(js.read_text())["behaviours"]["reverse"]["improvement_pct"] > 50


@ENV
@covers("bench sim", "bench random", "bench rollouts", "bench smooth-reward")
def test_benches_print_their_figures(rxr, user):
    js = user / "bench_sim.json"
    rxr("bench", "sim", "--track", "oval", "--workers", "1", "--json", js)
    b = json.loads(js.read_text())
    assert b["solver_failures"] == 0 and b["realtime_factor"] > 1 and b["rollouts_per_s"] > 0
    js = user / "bench_random.json"
    rxr("bench", "random", "--n", "3", "--track", "oval", "--workers", "1", "--json", js)
    b = json.loads(js.read_text())
    assert b["rollouts"] == 3 and b["finite_metrics"] == 3
    js = user / "bench_rollouts.json"
    rxr("bench", "rollouts", "--n", "2", "--track", "oval", "--workers", "1", "--engine", "local", "--json", js)
    b = json.loads(js.read_text())
    assert b["local_rollouts_per_s"] > 0 and b["local_abstained"] == 0 and "ray_rollouts_per_s" not in b
    js = user / "bench_smooth.json"
    r = rxr("bench", "smooth-reward", "--track", "circle", "--track", "family:hairpins:1", "--workers", "1", "--json", js)
    b = json.loads(js.read_text())
    # Circle: only the raw IMU ranks the smoothing answer above doing nothing; the hairpin track: every convention
    assert b["tracks_ranked_like_a_driver"] == {"E_S_lat": 1, "E_S_imu": 2, "E_S_ax": 1} and "E_S_imu 2/2" in r.stdout


@ENV
@covers("bench qp")
def test_bench_qp_solves_the_same_qps_with_each_solver(rxr, user):
    js = user / "bench_qp.json"
    r = rxr("bench", "qp", "--track", "oval", "--per-set", 5, "--solver", "hpipm", "--solver", "hpipm-direct",
            "--solver", "proxqp", "--json", js)
    b = json.loads(js.read_text())
    assert b["qps"] == 20 and [s["solver"] for s in b["solvers"]] == ["hpipm", "hpipm-direct", "proxqp"]
    assert "proxqp" in r.stdout
    hp, direct, px = b["solvers"]
    assert hp["dx_max"] == 0.0 and hp["failures"] == 0 and hp["speed_vs_hpipm"] == 1.0  # HPIPM is the reference
    assert direct["dx_max"] == 0.0 and direct["failures"] == 0  # the same solver on the same numbers
    assert px["failures"] == 0 and px["dx_median"] < 1e-2 and px["ms_median"] > 0
    bad = rxr("bench", "qp", "--solver", "gurobi", ok=False)
    assert bad.returncode == 1 and "unknown QP solver 'gurobi'" in bad.stderr


@ENV
@covers("results-index")
def test_results_index_lists_every_published_run(rxr, user):
    import shutil

    res = user / "results"
    shutil.copytree(REPO / "docs" / "results", res)
    (res / "junk.json").write_text('{"not": "a run"}')  # a JSON without commit and command is no run
    r = rxr("results-index", res, "--output", user / "index.md")
    text = (user / "index.md").read_text()
    runs = [p for p in (REPO / "docs" / "results").rglob("*.json") if "commit" in json.loads(p.read_text())]
    assert len(runs) >= 6 and f"{len(runs)} published runs" in r.stdout
    for p in runs:  # each run's row links its report and names its commit
        run = json.loads(p.read_text())
        rel = p.relative_to(REPO / "docs" / "results")
        assert rel.parent.as_posix() in text or rel.stem in text
        assert f"| {run['commit']} |" in text
    assert "junk" not in text and "89.00 %" in text  # the calibrated judge's headline
    bad = rxr("results-index", user / "nothing-here", ok=False)
    assert bad.returncode != 0 and "not a folder" in bad.stdout + bad.stderr


@ENV
@covers("audit-judge")
def test_audit_judge_reads_a_published_judges_completions(rxr, user):
    """The test completions of the two-stage SmolLM2 judge's seed 0 (published): the audit's table, its JSON, and
    the same accuracy as the run's own eval-decision report."""
    ev = REPO / "docs" / "results" / "smollm2-judge-balanced" / "evals"
    js = user / "audit.json"
    r = rxr("audit-judge", ev / "test-calibrated-50.completions.jsonl", "--json", js)
    rep, run = json.loads(js.read_text()), json.loads((ev / "test-calibrated-50.json").read_text())
    o = rep["overall"]
    assert o["cases"] == run["cases"] == 1600 and o["answer_right_pct"] == pytest.approx(run["accuracy_pct"], abs=0.01)
    assert o["parsed_pct"] == 100 and o["implied_right_pct"] > o["answer_right_pct"] + 5  # it answers off its reasoning
    assert "Reasoning audit" in r.stdout and "follows" in r.stdout
    bad = rxr("audit-judge", ev / "test-calibrated-50.completions.jsonl", "--dataset",
              REPO / "datasets" / "decision" / "train.jsonl", ok=False)  # the wrong windows
    assert bad.returncode == 1 and "not in the windows file" in bad.stderr
    none = user / "empty.jsonl"
    none.write_text("")
    bad = rxr("audit-judge", none, ok=False)
    assert bad.returncode == 1 and "holds no completions" in bad.stderr


# ------------------------------------------------ the paper's pipeline on the tiny model, chained

def LLM(fn):
    return pytest.mark.slow(pytest.mark.xdist_group("e2e-llm")(fn))


@pytest.fixture(scope="module")
def work(user) -> Path:
    w = user / "pipeline"
    w.mkdir()
    return w


@LLM
@covers("init-tiny")
def test_init_tiny(rxr, work):
    r = rxr("init-tiny", "--out", work / "tiny")
    assert "untrained" in r.stdout and json.loads((work / "tiny" / "config.json").read_text())["model_type"] == "qwen2"


@LLM
@covers("generate-decision-dataset")
def test_generate_decision_dataset(rxr, work):
    out = work / "decision"
    r = rxr("generate-decision-dataset", "--out", out, "--track", "oval", "--train-per-style", "2",
            "--test-per-style", "1")
    train, test = jsonl(out / "train.jsonl"), jsonl(out / "test.jsonl")
    card = json.loads((out / "card.json").read_text())
    assert len(test) == 8 and len(train) == 16  # eight styles
    assert all(len(w["labels"]) == 8 for w in train + test)
    assert set(card["own_instruction_rate"]["test"]) == {w["style"] for w in test}
    assert "class balance" in r.stdout


@LLM
@covers("generate-decision-dataset")
def test_generate_decision_dataset_writes_a_family_track_on_first_use(rxr, work):
    # A fresh machine has no mixed-7 yet: the command generates it into $RXR_HOME/tracks, as eval-control does
    # (a result script once stopped here on a new machine). Only the test split: one window a style.
    assert not (rxr.home / "tracks" / "mixed-7").exists()
    rxr("generate-decision-dataset", "--out", work / "decision-mixed", "--track", "mixed-7", "--train-per-style", "0",
        "--test-per-style", "1")
    test = jsonl(work / "decision-mixed" / "test.jsonl")
    assert (rxr.home / "tracks" / "mixed-7" / "global_waypoints.json").is_file()
    # one window a style; on mixed-7 the oscillating style finds no window (the card says so), the other seven do
    assert len(test) == len({w["style"] for w in test}) >= 7 and {w["track"] for w in test} == {"mixed-7"}


@LLM
@covers("generate-sft-dataset")
def test_generate_sft_dataset_both_roles(rxr, work):
    rxr("generate-sft-dataset", "--role", "mpc", "--teacher", "memories", "--per-behaviour", "3", "--rag-k", "0",
        "--output", work / "sft_mpc.jsonl")
    rxr("generate-sft-dataset", "--role", "decision", "--windows-file", work / "decision" / "train.jsonl", "--limit", "2",
        "--rag-k", "0", "--output", work / "sft_dec.jsonl")
    mpc, dec = jsonl(work / "sft_mpc.jsonl"), jsonl(work / "sft_dec.jsonl")
    assert len(mpc) == 12 and len(dec) == 16
    assert all("<answer>" in row["messages"][-1]["content"] for row in mpc + dec)


@LLM
@covers("sft")
def test_sft(rxr, work):
    r = rxr("sft", "--model", work / "tiny", "--dataset", work / "sft_mpc.jsonl", "--dataset", work / "sft_dec.jsonl",
            "--full", "--max-steps", "2", "--out", work / "sft")
    assert "trained 2 steps" in r.stdout and (work / "sft" / "config.json").is_file()
    assert len(jsonl(work / "sft" / "metrics.jsonl")) >= 1
    bad = rxr("sft", "--model", work / "tiny", "--out", work / "sft_none", ok=False)  # datasets may come from --config
    assert bad.returncode != 0 and "needs --dataset FILE" in bad.stdout + bad.stderr


@LLM
@covers("grpo-mpc", "plot-training")
def test_grpo_mpc_then_plot_training(rxr, work):
    r = rxr("grpo-mpc", "--model", work / "sft", "--out", work / "grpo_mpc", "--track", "oval", "--max-steps", "1",
            "--eval-steps", "0", "--rag-k", "0", "--max-completion-length", "48", "--workers", "1", "--merge")
    assert "trained 1 steps" in r.stdout and "0 infrastructure failures" in r.stdout
    comps = jsonl(work / "grpo_mpc" / "completions.jsonl")
    assert comps and all("r_drive" in json.dumps(c) for c in comps)
    assert (work / "grpo_mpc" / "merged" / "config.json").is_file()
    r = rxr("plot-training", work / "grpo_mpc")
    pngs = list((work / "grpo_mpc" / "plots").glob("*.png"))
    assert pngs and all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)


@LLM
@covers("grpo-decision")
def test_grpo_decision(rxr, work):
    d = work / "decision"
    r = rxr("grpo-decision", "--model", work / "sft", "--out", work / "grpo_dec", "--dataset", d / "train.jsonl",
            "--test-dataset", d / "test.jsonl", "--max-steps", "1", "--eval-steps", "0", "--rag-k", "0",
            "--num-generations", "2", "--max-completion-length", "32", "--merge")
    assert "trained 1 steps" in r.stdout and (work / "grpo_dec" / "merged" / "config.json").is_file()


@LLM
@covers("quantize")
def test_quantize_the_trained_driver(rxr, work):
    r = rxr("quantize", "--model", work / "grpo_mpc" / "merged", "--type", "q5_k_m", "--output", work / "driver.gguf")
    assert "tokenized identically" in r.stdout and (work / "driver.gguf").read_bytes()[:4] == b"GGUF"


@LLM
@covers("eval-control")
def test_eval_control_with_the_gguf_driver(rxr, work):
    js, comp = work / "eval_control.json", work / "eval_control.completions.jsonl"
    r = rxr("eval-control", "--model", work / "driver.gguf", "--track", "grand_tour", "--json", js, "--completions", comp,
            "--max-new-tokens", "300", "--rag-k", "0", "--verify")
    rep = json.loads(js.read_text())
    assert len(jsonl(comp)) == 20 and set(rep["behaviours"]) == {"centerline", "speed", "reverse", "smooth"}
    assert rep["extraction_failures"] == 0  # the grammar keeps every GGUF answer parseable
    ver = rep["verified"]  # the twin's row beside the model's: every checked answer has a verdict
    assert len(ver["prompts"]) == 20 and ver["rejected"] == sum(not p["ok"] for p in ver["prompts"])
    assert set(ver["behaviours"]) == set(rep["behaviours"]) and "With the digital twin" in r.stdout


@LLM
@covers("eval-decision")
def test_eval_decision_with_the_trained_judge(rxr, work):
    js = work / "eval_decision.json"
    rxr("eval-decision", "--model", work / "grpo_dec" / "merged", "--dataset", work / "decision" / "test.jsonl",
        "--json", js, "--max-new-tokens", "32", "--rag-k", "0", "--workers", "2")  # two processes, a thread each
    rep = json.loads(js.read_text())
    assert rep["cases"] == 64 and 0 <= rep["accuracy_pct"] <= 100
    assert rep["reasoning"]["overall"]["cases"] == 64  # the reasoning audit of its completions
    assert rep["reasoning"]["overall"]["answer_right_pct"] == pytest.approx(rep["accuracy_pct"], abs=0.01)


@LLM
@covers("tiny-judge")
def test_tiny_judge_chooses_checkpoint_and_seed_on_validation_then_tests_once(rxr, work):
    from robotxr1_cli.recipes.judge import STAGE_NAMES, render_judge_from

    out, pub = work / "tiny_judge", work / "published_judge"
    bad = rxr("tiny-judge", "--sft", work / "nothing", "--out", out, ok=False)
    assert bad.returncode == 1 and "no model there" in bad.stderr and not out.exists()
    r = rxr("tiny-judge", "--sft", work / "sft", "--out", out, "--steps", 8, "--save-every", 2, "--decision-sft-windows", 3,
            "--seeds", "0,1", "--grpo-decision-steps", 1, "--validation-per-style", 1, "--eval-windows", 2,
            "--calibrate-steps", 4, "--calibrate-every", 2, "--publish", pub)  # balanced rows: the default
    assert f"wrote {out / 'report.md'}" in r.stdout.replace("\n", "")
    res = json.loads((out / "results.json").read_text())
    rows = jsonl(out / "decision" / "sft_decision.jsonl")  # --balance: True and False alike per instruction
    by = {(k, lab): sum(r["instruction"] == k and r["label"] == lab for r in rows) for k in {r["instruction"] for r in rows}
          for lab in (True, False)}
    assert all(by[(k, True)] == by[(k, False)] or 0 in (by[(k, True)], by[(k, False)]) for k, _ in by)
    assert len(rows) > 3 * 8 and res["config"]["balance"] is True  # a minority label was repeated
    natural = jsonl(out / "decision" / "sft_decision_natural.jsonl")  # calibration: the rows as they come, 3 x 8
    assert len(natural) == 3 * 8 and sorted(map(json.dumps, natural)) == sorted(set(map(json.dumps, rows)))
    cal = json.loads((out / "decision" / "calibrated" / "rxr_train.json").read_text())["config"]
    assert (cal["model"], cal["learning_rate"], cal["max_steps"]) == (str(out / "decision" / "sft"), 2e-4, 4)
    stage = res["stage_validation"]
    # four saves of the balanced stage, two of the calibration: every one is judged (the trainers keep only the
    # newest three unless told otherwise), numbered on from the stage before
    assert [(d["stage"], d["step"]) for d in stage] == [("judge", 2), ("judge", 4), ("judge", 6), ("judge", 8),
                                                        ("calibration", 10), ("calibration", 12)]
    assert all(d["windows"] == 8 and d["set"] == "validation" for d in stage)
    best = max(stage, key=lambda d: (d["accuracy_pct"], -d["step"]))  # the best checkpoint; a tie: the earlier
    assert res["choice"]["step"] == best["step"]
    start = yaml.safe_load((out / "grpo_dec_s1" / "pipeline_config.yaml").read_text())["model"]
    # grpo-decision starts from the chosen checkpoint (steps 8 and 12: the stages' final models)
    where = {2: "sft/checkpoints/checkpoint-2", 4: "sft/checkpoints/checkpoint-4", 6: "sft/checkpoints/checkpoint-6",
             8: "sft", 10: "calibrated/checkpoints/checkpoint-2", 12: "calibrated"}
    assert start == str(out / "decision" / where[best["step"]])
    trained = json.loads((out / "grpo_dec_s1" / "rxr_train.json").read_text())["config"]
    assert (trained["learning_rate"], trained["num_generations"]) == (2e-4, 4)  # the tiny model's settings, whatever
    # the checkpoint (a checkpoint without the tiny marker would train at the 3B defaults)
    seeds = res["grpo_validation"]
    assert [d["seed"] for d in seeds] == [0, 1]
    assert res["choice"]["seed"] == max(seeds, key=lambda d: (d["accuracy_pct"], -d["seed"]))["seed"]
    test = res["decision"]  # only the two chosen judges see the test windows
    assert [(d["model"], d["set"], d["windows"], d["cases"]) for d in test] == [("sft", "test", 2, 16),
                                                                               ("sft+grpo", "test", 2, 16)]
    assert test[1]["seed"] == res["choice"]["seed"] and test[0]["step"] == res["choice"]["step"]
    text = (out / "report.md").read_text()
    assert f"Chosen: the {STAGE_NAMES[best['stage']]} at step {best['step']} " in text
    assert res["choice"]["stage"] == best["stage"] and "| Drive on the racing line |" in text
    assert "then 4 steps on the natural rows at lr 0.0002" in text and "[calibration on the natural rows, step 12]" in text
    assert (pub / "tiny-judge.md").read_text() == text and render_judge_from(out) == text
    js = json.loads((pub / "tiny-judge.json").read_text())
    assert js["command"].startswith("rxr tiny-judge") and js["choice"] == res["choice"] and js["commit"]
    assert js["decision"][1]["accuracy"] == test[1]["accuracy_pct"]
    again = rxr("tiny-judge", "--sft", work / "sft", "--out", out, ok=False)  # nothing of the first run is touched
    assert again.returncode == 1 and "holds an earlier tiny-judge run" in again.stderr and "--resume" in again.stderr
    assert json.loads((out / "results.json").read_text()) == res
    args = ["--sft", work / "sft", "--out", out, "--steps", 8, "--save-every", 2, "--decision-sft-windows", 3, "--seeds", "0,1",
            "--grpo-decision-steps", 1, "--validation-per-style", 1, "--eval-windows", 2, "--calibrate-steps", 4,
            "--calibrate-every", 2]
    other = rxr("tiny-judge", *args[:-1], 3, "--resume", ok=False)  # other settings: nothing is kept, nothing runs
    assert other.returncode == 1 and "started with other settings (calibrate_every)" in " ".join(other.stderr.split())
    # --resume after a finished run: every training stage is kept, and the numbers come out the same
    weights = out / "decision" / "sft" / "model.safetensors"
    mtime = weights.stat().st_mtime_ns
    rxr("tiny-judge", *args, "--resume")
    kept = json.loads((out / "results.json").read_text())
    stages = ["sft decision (judge stage)", "sft decision (calibration)", "grpo-decision seed 0", "grpo-decision seed 1"]
    assert (kept["resumed"], kept["kept"], kept["continued"]) == (True, stages, [])
    assert weights.stat().st_mtime_ns == mtime and not set(stages) & set(kept["times"]) and not kept["job_times"]
    def numbers(rows: list[dict]) -> list[dict]:
        return [{k: v for k, v in d.items() if k != "wall_seconds"} for d in rows]

    for key in ("stage_validation", "grpo_validation", "decision"):
        assert numbers(kept[key]) == numbers(res[key]), key
    assert kept["choice"] == res["choice"]
    assert "Resumed (`--resume`): kept from the interrupted run" in (out / "report.md").read_text()
    # a run cut off in calibration, after its checkpoint at step 2: it goes on from there; the judge stage is kept
    cal_dir = out / "decision" / "calibrated"
    (cal_dir / "rxr_train.json").unlink()
    shutil.rmtree(cal_dir / "checkpoints" / "checkpoint-4")
    rxr("tiny-judge", *args, "--resume")
    cut = json.loads((out / "results.json").read_text())
    assert cut["kept"][0] == "sft decision (judge stage)" and cut["continued"] == ["sft decision (calibration)"]
    assert json.loads((cal_dir / "rxr_train.json").read_text())["resumed_from"].endswith("checkpoint-2")
    same_start = cut["choice"]["stage"] == "judge" and cut["choice"]["step"] == res["choice"]["step"]
    # grpo-decision is kept only when it would start from the same, kept model; from calibration it trains again
    assert ("grpo-decision seed 0" in cut["kept"]) == same_start and weights.stat().st_mtime_ns == mtime


@LLM
@covers("ask")
def test_ask_the_driver(rxr, work):
    r = rxr("ask", "Drive at 2 m/s", "--model", work / "driver.gguf", "--drive", "--track", "oval", "--rag-k", "0",
            "--max-new-tokens", "300")
    assert "parsed parameters" in r.stdout and "E_V on oval" in r.stdout


@LLM
@covers("deploy-chat")
def test_deploy_chat_scripted_with_driver_and_judge(rxr, work):
    script, log = work / "chat.txt", work / "chat.jsonl"
    script.write_text("Drive smoothly\n/wait 6\nReverse the car\n/wait 6\n")
    rxr("deploy-chat", "--model", work / "driver.gguf", "--judge-model", work / "grpo_dec" / "merged", "--decision",
        "--decision-every", "3", "--track", "oval", "--speed", "0", "--script", script, "--log", log,
        "--max-new-tokens", "300", "--rag-k", "0")
    events = jsonl(log)
    kinds = {e["type"] for e in events}
    assert {"instruction", "answer", "state", "decision"} <= kinds, kinds
    assert [e["text"] for e in events if e["type"] == "instruction"][:2] == ["Drive smoothly", "Reverse the car"]


@LLM
@covers("serve")
def test_serve_answers_an_openai_request(rxr, work):
    # started as a background job is (SIGINT ignored): Ctrl-C / SIGINT must still stop it
    p = rxr.popen("serve", "--model", work / "driver.gguf", "--port", "0", "--role", "mpc", "--name", "driver",
                  "--twin-track", "oval", sigint_ignored=True)
    try:
        out = ask_server(p, "driver", 48)
        assert out["model"] == "driver" and out["choices"][0]["message"]["content"]
        assert out["rxr_verdict"]["track"] == "oval" and out["rxr_verdict"]["ok"] in (True, False, None)
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(timeout=60)
    assert p.returncode == 0


@LLM
@covers("bench inference")
def test_bench_inference(rxr, work):
    js = work / "bench_inference.json"
    rxr("bench", "inference", "--model", work / "driver.gguf", "--limit", "1", "--new-tokens", "8", "--rag-k", "0",
        "--json", js)
    assert json.loads(js.read_text())


# ------------------------------------------------------------ the whole recipe, at a CI budget


@pytest.mark.slow
@pytest.mark.xdist_group("e2e-pipeline")
@covers("tiny-pipeline", "trend")
def test_tiny_pipeline_smoke_budget_writes_every_table(rxr, user):
    from robotxr1_cli.recipes.report import render_from

    out, pub = user / "tiny-pipeline", user / "published"
    r = rxr("tiny-pipeline", "--out", out, "--budget", "smoke", "--publish", pub, "--decision-sft-windows", 3)
    assert f"wrote {out / 'report.md'}" in r.stdout.replace("\n", "")
    text = (out / "report.md").read_text()
    for row in ("default MPC", "oracle (ceiling)", "tiny untrained", "tiny SFT [paper]", "tiny SFT [rxr]",
                "tiny SFT+GRPO [paper] seed 0", "tiny SFT+GRPO [rxr] seed 0", "tiny SFT Q5_K_M [rxr]",
                "tiny SFT+GRPO Q5_K_M [rxr] seed 0 + twin", "Always answering False", "## Done when",
                "## Validation (held-out generated tracks", "mixed-100 %"):
        assert row in text, row
    assert "| **total** |" in text and render_from(out) == text
    # both recipes learn from the paper's SFT data: one SFT run, shared; each recipe trains its own GRPO on its tracks
    assert (out / "upstream" / "sft" / "config.json").is_file() and not (out / "oracle-oval").exists()
    rows = jsonl(out / "rxr" / "grpo_mpc_s0" / "completions.jsonl")
    assert {x["track"] for x in rows} <= {"circle", "mixed-0", "mixed-1", "mixed-2", "mixed-3"} and rows
    assert {x["track"] for x in jsonl(out / "paper" / "grpo_mpc_s0" / "completions.jsonl")} == {"circle"}
    assert (out / "rxr" / "grpo_mpc_s0" / "plots" / "training.png").is_file()
    res = json.loads((out / "results.json").read_text())
    assert res["config"]["seeds"] == [0] and res["config"]["sft_steps"] == 2  # the smoke budget, not the hour
    assert {r["track"] for r in res["validation"]} == {"mixed-100"}
    assert (pub / "tiny-pipeline.md").read_text() == text
    js = json.loads((pub / "tiny-pipeline.json").read_text())
    assert set(js) >= {"commit", "command", "seconds", "rows", "decision"} and js["command"].startswith("rxr tiny-pipeline")
    models = {(x["model"], x["recipe"], x["quant"], x["twin"]) for x in js["rows"]}
    assert {("default", None, None, False), ("sft", "paper", "f32", False), ("sft+grpo", "rxr", "q5_k_m", True)} <= models
    grpo = [x for x in js["rows"] if x["model"] == "sft+grpo"]
    assert {(x["recipe"], x["teacher"], x["seed"], x["quant"], x["twin"]) for x in grpo} == {
        (r, "upstream", 0, q, tw) for r in ("paper", "rxr") for q, tw in
        (("f32", False), ("q5_k_m", False), ("q5_k_m", True))}
    assert all(x["extraction_failures"] == 20 and x["improvement"] is None for x in grpo if not x["twin"])
    assert {(d["model"], d["windows"]) for d in js["decision"]} == {("untrained", 1), ("sft", 2), ("sft+grpo", 2)}
    # the judges start from the judge stage's SFT (decision rows only, on the shared SFT); the drivers from the shared
    judge = out / "decision" / "sft"
    stage_rows = jsonl(out / "decision" / "sft_decision.jsonl")
    assert (judge / "config.json").is_file() and {r["role"] for r in stage_rows} == {"decision"}
    assert len(stage_rows) == 3 * 8 and js["config"]["decision_sft_windows"] == 3  # --decision-sft-windows 3
    assert yaml.safe_load((out / "grpo_dec_s0" / "pipeline_config.yaml").read_text())["model"] == str(judge)
    assert "tiny SFT Q5_K_M [rxr, judge stage]" in text and res["decision"][1]["source"].endswith("sft-q5_k_m.gguf")
    assert {d["model"] for d in js["decision_validation"]} == {"sft", "sft-shared", "sft+grpo"}
    # a run cut off in rxr's grpo-mpc job: --resume keeps every other stage and trains that one again
    (out / "rxr" / "grpo_mpc_s0" / "rxr_train.json").unlink()
    weights = out / "upstream" / "sft" / "model.safetensors"
    mtime = weights.stat().st_mtime_ns
    rxr("tiny-pipeline", "--out", out, "--budget", "smoke", "--decision-sft-windows", 3, "--resume")
    again = json.loads((out / "results.json").read_text())
    assert again["kept"] == ["init-tiny", "sft upstream (short prompts)", "sft upstream (real prompts)",
                             "sft decision (judge stage)", "grpo-mpc paper seed 0", "grpo-decision seed 0"]
    assert list(again["job_times"]) == ["grpo-mpc rxr seed 0"] and weights.stat().st_mtime_ns == mtime
    paper_rows = [{k: v for k, v in x.items() if k != "wall_seconds"} for x in res["control"] if x.get("recipe") != "rxr"]
    assert [{k: v for k, v in x.items() if k != "wall_seconds"} for x in again["control"]
            if x.get("recipe") != "rxr"] == paper_rows  # the kept models drive B' as they did
    assert "kept from the interrupted run in the same folder: init-tiny, " in (out / "report.md").read_text()
    # the trend sets this smoke run (2 grpo-mpc steps) beside the published hour (10), in budget order
    trend, png, csv = user / "trend" / "trend.md", user / "trend" / "trend.png", user / "trend" / "trend.csv"
    r = rxr("trend", REPO / "docs" / "results" / "tiny-pipeline.json", pub / "tiny-pipeline.json", "--output", trend,
            "--plot", png, "--csv", csv)
    assert f"wrote {trend}" in r.stdout.replace("\n", "") and png.stat().st_size > 10_000
    paper = trend.read_text().split("## paper")[1].split("## rxr")[0]
    hour = json.loads((REPO / "docs" / "results" / "tiny-pipeline.json").read_text())["commit"]
    assert paper.index("| 2 + 2 | 2 |") < paper.index("| 80 + 120 | 10 |") and f"`{hour}`" in paper
    assert len(csv.read_text().splitlines()) == 1 + 4  # the header, two runs x two recipes
    bad = user / "old.json"
    bad.write_text(json.dumps({"summary": {}}))
    r = rxr("trend", bad, "--output", user / "trend" / "x.md", ok=False)
    assert r.returncode == 1 and "its config lacks" in r.stderr and not (user / "trend" / "x.md").exists()
