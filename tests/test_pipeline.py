"""The tiny pipeline's parts off the training path: shared evaluation memory, the report's checks, the published
numbers, and the parallel trainer runner's failure path."""

import json

import pytest

from robotxr1_cli.env.rollout import RolloutConfig
from robotxr1_cli.eval.control import EvalControlConfig, EvalMemo, run_eval_control
from robotxr1_cli.recipes.report import done_when, mean_sd, published_json, render_report, summary, wall_hits
from robotxr1_cli.sources import ParamsFile


def _table(tmp_path, smooth: dict) -> ParamsFile:
    f = tmp_path / f"p{len(list(tmp_path.iterdir()))}.json"
    f.write_text(json.dumps({"reverse": {"v_min": -2, "v_max": -1}, "smooth": smooth}))
    return ParamsFile(str(f))


def test_eval_memo_drives_each_answer_once_across_models_and_changes_no_number(tmp_path):
    cfg = EvalControlConfig(track="oval", workers=1)
    a, b = _table(tmp_path, {"v_max": 2.0}), _table(tmp_path, {"v_max": 2.5})
    plain = [run_eval_control(cfg, m).to_json() for m in (a, b)]
    memo = EvalMemo()
    first = run_eval_control(cfg, a, memo=memo).to_json()
    n = len(memo.rollouts)
    second = run_eval_control(cfg, b, memo=memo).to_json()
    assert n == 3 and len(memo.rollouts) == 4  # the default and the reverse set were not driven again
    for p, m in zip(plain, (first, second)):
        assert m["improvement_pct"] == p["improvement_pct"] and m["behaviours"] == p["behaviours"]
    again = run_eval_control(EvalControlConfig(track="oval", workers=1, protocol="train"), a, memo=memo)
    assert len(memo.rollouts) == 7 and again.protocol == "train"  # another protocol is another drive


def test_twin_verdicts_are_cached_across_calls():
    from robotxr1_cli.env.twin import check_from_start

    rcfg = RolloutConfig(track="oval", protocol="paper")
    cache: dict = {}
    bad = {"qn": 0, "qalpha": 0, "v_min": 5}
    v1 = check_from_start(rcfg, [(bad, False), (None, False)], workers=1, cache=cache)
    assert v1[1] is None and not v1[0].ok and len(cache) == 1
    v2 = check_from_start(rcfg, [(bad, False), ({}, False)], workers=1, cache=cache)
    assert v2[0] is v1[0] and v2[1].ok and len(cache) == 2  # the same Verdict object: not checked again


def _row(name, model, imp, recipe=None, seed=None, quant="f32", twin=False, crashed=0, track="grand_tour"):
    prompts = [{"prompt": "p", "crashed": i < crashed, "contacts": 2 if i < crashed else 0} for i in range(5)]
    behaviours = {"speed": {"error": 1.0, "improvement_pct": imp, "prompts": prompts}}
    if twin:
        behaviours["speed"]["wall_hits"] = 0
    return {"name": name, "model": model, "recipe": recipe, "teacher": "upstream" if recipe else None, "seed": seed,
            "quant": quant, "twin": twin, "track": track, "improvement_pct": imp, "extraction_failures": 0,
            "behaviours": behaviours, "rejected": crashed, "reasons": {"contact": crashed} if crashed else {},
            "check_s_median": 1.0}


def _decision(name, model, acc, windows, recipe="rxr", seed=None):
    per = {k: {"accuracy_pct": acc} for k in ("stopped", "reversing", "forward", "oscillating", "left_wall",
                                                "centerline", "fast", "raceline")}
    return {"name": name, "model": model, "recipe": recipe, "seed": seed, "accuracy_pct": acc, "windows": windows,
            "cases": 8 * windows, "extraction_failures": 0, "always_false_baseline_pct": 70.0, "per_instruction": per}


def _results(tmp_path, paper_grpo, rxr_grpo, paper_sft=-100.0, rxr_sft=5.0, dec=(80.0, 87.5, 86.0)):
    control = [_row("default MPC", "default", 0.0)]
    val = []
    for recipe, sft, grpo in (("paper", paper_sft, paper_grpo), ("rxr", rxr_sft, rxr_grpo)):
        control.append(_row(f"tiny SFT [{recipe}]", "sft", sft, recipe, crashed=1))
        val.append(_row(f"tiny SFT [{recipe}]", "sft", sft, recipe, track="mixed-100"))
        for seed, g in enumerate(grpo):
            control.append(_row(f"tiny SFT+GRPO [{recipe}] seed {seed}", "sft+grpo", g, recipe, seed))
            control.append(_row(f"tiny SFT+GRPO Q5_K_M [{recipe}] seed {seed}", "sft+grpo", g, recipe, seed, "q5_k_m",
                                crashed=1))
            control.append(_row(f"tiny SFT+GRPO Q5_K_M [{recipe}] seed {seed} + twin", "sft+grpo", 0.0, recipe, seed,
                                "q5_k_m", twin=True))
            val.append(_row(f"tiny SFT+GRPO [{recipe}] seed {seed}", "sft+grpo", g, recipe, seed, track="mixed-100"))
    decision = [_decision("tiny SFT [rxr]", "sft", dec[0], 200)] + [
        _decision(f"tiny SFT+GRPO [rxr] seed {s}", "sft+grpo", a, 200, seed=s) for s, a in enumerate(dec[1:])]
    return {"config": {"recipes": ["paper", "rxr"], "seeds": list(range(len(paper_grpo))), "out": str(tmp_path),
                       "eval_protocol": "paper", "smooth_metric": "E_S_imu", "sft_short_steps": 1, "sft_steps": 1,
                       "grpo_mpc_steps": 1, "grpo_prompts_per_step": 1, "grpo_learning_rate": 2e-4, "grpo_beta": 0.04,
                       "grpo_decision_steps": 1},
            "recipes": {"paper": {"teacher": "upstream", "grpo_tracks": "circle", "about": "a"},
                        "rxr": {"teacher": "oracle", "grpo_tracks": "circle,family:mixed:4", "about": "b"}},
            "control": control, "validation": val, "decision": decision, "wall_hits": [], "train_tracks": ["circle"],
            "times": {"x": 1.0}, "seconds": 1.0, "commit": "abc", "command": "rxr tiny-pipeline"}


def test_done_when_says_what_it_could_not_measure(tmp_path):
    res = _results(tmp_path, paper_grpo=[None, None], rxr_grpo=[1.0, 2.0])
    res["decision"] = [d | {"windows": 50, "cases": 400} for d in res["decision"]]
    lines = done_when(res)
    assert len(lines) == 3 and "**not measured**" in lines[0]
    assert "**not measured on all 200 windows**" in lines[2] and "the hour and long budgets" in lines[2]


def test_done_when_reads_the_seed_spread_and_the_paper_s_numbers(tmp_path):
    res = _results(tmp_path, paper_grpo=[-50.0, -40.0, -60.0], rxr_grpo=[4.0, 6.0, 2.0])
    s = summary(res)
    assert s["paper"]["grpo_f32"] == pytest.approx((-50.0, 10.0)) and s["paper"]["sft_f32"] == (-100.0, 0.0)
    assert s["paper"]["grpo_twin"] == (0.0, 0.0)
    lines = done_when(res)
    assert "gain +50.0 is more than twice the seed spread (20.0): **met**" in lines[0]
    assert "SFT+GRPO +4.0 ± 2.0" in lines[1] and "**met**" in lines[1]
    assert "87.50 %" in lines[2] and "**met**" in lines[2]  # the best seed, on all 200 windows
    res = _results(tmp_path, paper_grpo=[-95.0, -80.0, -110.0], rxr_grpo=[-1.0, 1.0, 0.5], dec=(80.0, 86.0, 85.0))
    lines = done_when(res)
    assert all("**not met**" in x for x in lines), lines  # gain 5 < 2 x 15; +0.2 is 4.8 below its SFT; 86.00 %
    assert mean_sd([None, 1.0]) == (1.0, 0.0) and mean_sd([None]) is None


def test_the_driver_check_takes_the_recipe_validation_prefers_never_b_prime(tmp_path):
    from robotxr1_cli.recipes.report import best_recipe

    res = _results(tmp_path, paper_grpo=[-50.0, -40.0, -60.0], rxr_grpo=[4.0, 6.0, 2.0])
    assert best_recipe(res)[0] == "rxr"
    for r in res["validation"]:  # validation now prefers the paper recipe; B' still prefers rxr
        if r["recipe"] == "paper" and r["model"] == "sft+grpo":
            r["improvement_pct"] = 30.0
    best, why = best_recipe(res)
    assert best == "paper" and "SFT+GRPO +30.0 against rxr +4.0" in why
    line = done_when(res)[1]
    assert "rxr's best recipe, paper, chosen on validation" in line and "SFT+GRPO -50.0 ± 10.0" in line
    assert "**not met**" in line
    res["config"]["recipes"] = ["rxr"]
    assert best_recipe(res)[0] == "rxr"


def test_the_decision_check_reads_the_seed_chosen_on_validation_windows(tmp_path):
    res = _results(tmp_path, paper_grpo=[-50.0, -40.0], rxr_grpo=[4.0, 6.0], dec=(80.0, 90.0, 85.0))
    assert "(tiny SFT+GRPO [rxr] seed 0, the best on the test windows)" in done_when(res)[2]  # an older run
    res["decision_choice"] = {"seed": 1, "name": "tiny SFT+GRPO [rxr] seed 1", "windows": 16, "track": "mixed-100",
                              "validation": {"tiny SFT+GRPO [rxr] seed 0": 60.0, "tiny SFT+GRPO [rxr] seed 1": 70.0}}
    res["decision_validation"] = [_decision("tiny SFT+GRPO [rxr] seed 0", "sft+grpo", 60.0, 16, seed=0),
                                  _decision("tiny SFT+GRPO [rxr] seed 1", "sft+grpo", 70.0, 16, seed=1)]
    line = done_when(res)[2]
    assert "(tiny SFT+GRPO [rxr] seed 1, chosen on validation windows)" in line and "85.00 %" in line
    assert "**not met**" in line  # seed 0 reaches 90 % on test, but test chooses nothing
    assert "no better than always answering False" not in line
    res["decision"][-1]["accuracy_pct"] = 70.0  # the always-False baseline of these rows
    assert "no better than always answering False (70.00 %)" in done_when(res)[2]
    assert "| above always False? | yes | yes | no |" in render_report(res)
    text = render_report(res)
    assert "| tiny SFT+GRPO [rxr] seed 1 | 70.00 | 0 |" in text and "driven on mixed-100" in text
    assert published_json(res)["decision_choice"]["seed"] == 1


def test_report_and_published_numbers_agree(tmp_path):
    res = _results(tmp_path, paper_grpo=[-50.0, -40.0, -60.0], rxr_grpo=[4.0, 6.0, 2.0])
    text = render_report(res)
    assert "| paper | -100.0 ± 0.0 | -50.0 ± 10.0 | -100.0 ± 0.0 | -50.0 ± 10.0 |" in text and "## Done when" in text
    assert "| tiny SFT+GRPO Q5_K_M [rxr] seed 0 + twin | +4.0 -> +0.0 | 0 | - | 1 -> 0 | 1.00 |" in text
    pub = published_json(res)
    row = next(r for r in pub["rows"] if r["name"] == "tiny SFT [paper]")
    assert row == {"model": "sft", "name": "tiny SFT [paper]", "recipe": "paper", "teacher": "upstream", "seed": None,
                   "quant": "f32", "twin": False, "track": "grand_tour", "improvement": -100.0, "wall_hits": 1,
                   "wall_contacts": 2, "extraction_failures": 0}
    twin = next(r for r in pub["rows"] if r["twin"])
    assert twin["wall_contacts"] is None and twin["wall_hits"] == 0 and twin["quant"] == "q5_k_m"
    assert len(pub["rows"]) == len(res["control"]) and pub["validation"][0]["track"] == "mixed-100"
    assert pub["summary"]["rxr"]["grpo_f32"] == [4.0, 2.0] and len(pub["done_when"]) == 3
    assert pub["config"]["grpo_mpc_steps"] == 1 and pub["config"]["seeds"] == [0, 1, 2]  # what a trend reads
    assert "out" not in pub["config"]  # the run's own folder stays out of a published file
    assert wall_hits(res["control"][-1]) == 0  # a twin row counts the hits after the shield


def test_a_failed_trainer_stops_the_pipeline_with_its_log(tmp_path):
    from robotxr1_cli.errors import RxrError
    from robotxr1_cli.recipes.common import run_parallel

    times: dict = {}
    bad = {"model": str(tmp_path / "no-such-model"), "out": str(tmp_path / "run"), "max_steps": 1}
    with pytest.raises(RxrError, match="grpo-decision x failed .exit 1"):
        run_parallel([("grpo-decision x", "grpo-decision", bad)], 2, 1, times, lambda s: None)
    assert list(times) == ["grpo-decision x"] and times["grpo-decision x"] > 0
    assert (tmp_path / "run" / "log.txt").read_text().strip()  # what the trainer said is kept


def test_a_job_that_waits_on_another_starts_only_after_it_finished(tmp_path):
    """The judge stage's SFT runs before the grpo-decision jobs that start from its model: here the job it waits on
    fails, so the waiting job never starts, though a second slot is free."""
    from robotxr1_cli.errors import RxrError
    from robotxr1_cli.recipes.common import run_parallel

    def bad(name):
        return {"model": str(tmp_path / "no-such-model"), "out": str(tmp_path / name), "max_steps": 1}

    jobs = [("first", "grpo-decision", bad("a")), ("waits", "grpo-decision", bad("b"))]
    times: dict = {}
    with pytest.raises(RxrError, match="first failed"):
        run_parallel(jobs, 2, 1, times, lambda s: None, after={"waits": "first"})
    assert list(times) == ["first"] and not (tmp_path / "b").exists()
    times = {}
    with pytest.raises(RxrError):  # without the wait both start side by side
        run_parallel(jobs, 2, 1, times, lambda s: None)
    assert set(times) == {"first", "waits"}
    with pytest.raises(ValueError, match="wait on each other"):
        run_parallel(jobs, 2, 1, {}, lambda s: None, after={"waits": "first", "first": "waits"})
    with pytest.raises(ValueError, match="not in the list"):
        run_parallel(jobs, 2, 1, {}, lambda s: None, after={"waits": "nobody"})


def test_an_oracle_teacher_gets_its_sft_data_and_a_validation_row(tmp_path, monkeypatch):
    """The recipes default to the paper's data; ``--teacher oracle`` takes this path (data from the oval's oracle,
    its own answers scored on validation from the oval's table)."""
    from robotxr1_cli.files import read_jsonl
    from robotxr1_cli.recipes.config import PipelineConfig
    from robotxr1_cli.recipes.pipeline import _Evaluator, sft_data, teacher_key

    monkeypatch.setenv("RXR_HOME", str(tmp_path / "home"))
    cfg = PipelineConfig.for_budget("smoke", out=str(tmp_path / "run"), teacher="oracle")
    cfg.check()
    assert {cfg.recipe(n).teacher for n in cfg.recipes} == {"oracle"} and teacher_key("oracle", "oval") == "oracle-oval"
    card = sft_data(cfg, "oracle", tmp_path)
    real = read_jsonl(tmp_path / "sft_real.jsonl")
    mpc = [r for r in real if r["role"] == "mpc"]
    assert card["rows"] == len(mpc) == 4 * cfg.per_behaviour and len(real) - len(mpc) == 8 * cfg.decision_windows
    assert {r["params"]["v_max"] for r in mpc if r["behaviour"] == "reverse"} == {-1.0}  # the oval's table
    ev = _Evaluator(cfg, tmp_path)
    (row,) = ev.validation("oracle", "oracle-oval teacher", {"model": "teacher"}, table_track="oval")
    assert row["track"] == "mixed-100" and row["improvement_pct"] is not None and row["extraction_failures"] == 0


def test_the_judge_stage_reasons_in_the_chosen_style_with_the_budget_it_needs():
    from robotxr1_cli.datagen.labels import COLUMNS, explain, read_windows
    from robotxr1_cli.paths import TRAIN_WINDOWS
    from robotxr1_cli.recipes.config import PipelineConfig
    from robotxr1_cli.recipes.pipeline import decision_stage_rows

    rules = PipelineConfig.for_budget("smoke")
    cols = PipelineConfig.for_budget("smoke", decision_reasoning="columns")
    assert rules.decision_budget() == rules.decision_tokens == 96 and cols.decision_budget() == 256
    assert PipelineConfig.for_budget("smoke", decision_reasoning="columns", decision_sft_steps=0).decision_budget() == 96
    a, b = decision_stage_rows(rules), decision_stage_rows(cols)
    assert [r["messages"][:-1] for r in a] == [r["messages"][:-1] for r in b]  # the same prompts
    w = read_windows(TRAIN_WINDOWS, rules.decision_sft_windows)[0]
    for ra, rb in zip(a[:8], b[:8]):
        key = ra["instruction"]
        assert explain(w, key)[0] in ra["messages"][-1]["content"]
        assert rb["messages"][-1]["content"].startswith(f"<reasoning>{COLUMNS[key][0]}: ")
        assert ra["label"] == rb["label"] and f"Adhering to Human: {ra['label']}" in rb["messages"][-1]["content"]


def test_the_trend_orders_runs_by_budget_and_tests_the_gain_against_the_spread(tmp_path):
    from robotxr1_cli.errors import BadData
    from robotxr1_cli.recipes.trend import load_run, trend_rows, write_trend

    files = []
    for steps, grpo in ((40, [10.0, 12.0, 14.0]), (10, [-50.0, -40.0, -60.0])):  # written longest first
        res = _results(tmp_path, paper_grpo=grpo, rxr_grpo=[4.0, 6.0, 2.0], dec=(80.0, 86.0, 85.0))
        res["config"]["grpo_mpc_steps"] = steps
        res["config"].update(sft_short_steps=80, sft_steps=120, decision_sft_steps=150)
        res.update(seconds=1234.0, **({"resumed": True, "kept": ["init-tiny"], "continued": []} if steps == 40 else {}))
        p = tmp_path / f"run{steps}.json"
        p.write_text(json.dumps(published_json(res)))
        files.append(p)
    rows = trend_rows([load_run(p) for p in files])
    assert [(r["recipe"], r["grpo_mpc_steps"]) for r in rows] == [("paper", 10), ("paper", 40), ("rxr", 10),
                                                                  ("rxr", 40)]
    short, long = rows[0], rows[1]
    assert (short["seconds"], long["seconds"]) == (1234.0, None)  # a resumed run's seconds are no run's whole time
    assert short["gain"] == pytest.approx(50.0) and short["twice_spread"] == pytest.approx(20.0)
    assert short["closed_loop_helps"] and long["gain"] == pytest.approx(112.0) and long["closed_loop_helps"]
    assert rows[2]["closed_loop_helps"] is False and rows[2]["gain"] == pytest.approx(4.0 - 5.0)  # SFT +5
    assert long["decision"] is None and rows[3]["decision"] == 86.0  # the rxr judges; the best on test (no choice)
    out = tmp_path / "trend.md"
    write_trend(files, out, tmp_path / "trend.png")
    text = out.read_text()
    assert "| 80 + 120 | 10 | 150 | 1 | 3 | -100.0 | -50.0 ± 10.0 | -100.0 | -50.0 ± 10.0 |" in text
    assert text.index("| 80 + 120 | 10 |") < text.index("| 80 + 120 | 40 |") and "![trend](trend.png)" in text
    assert (tmp_path / "trend.png").stat().st_size > 10_000
    old = json.loads(files[0].read_text())
    del old["config"]
    files[0].write_text(json.dumps(old))
    with pytest.raises(BadData, match="config lacks sft_short_steps"):
        load_run(files[0])
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(BadData, match="not JSON"):
        load_run(tmp_path / "bad.json")
    with pytest.raises(BadData, match="no runs given"):
        write_trend([], out)
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"summary": {}, "config": {k: 1 for k in ("sft_short_steps", "sft_steps",
                                 "grpo_mpc_steps", "decision_sft_steps", "grpo_decision_steps")}}))
    with pytest.raises(BadData, match="no recipe in any run's summary"):
        write_trend([empty], out, tmp_path / "x.png")
    with pytest.raises(BadData, match="cannot read it"):
        load_run(tmp_path)  # a folder
    one = json.loads(files[1].read_text())
    one["config"]["seeds"] = [0]
    files[1].write_text(json.dumps(one))
    assert all(r["closed_loop_helps"] is None for r in trend_rows([load_run(files[1])]))  # no spread to beat


@pytest.mark.slow
def test_tiny_judge_without_an_sft_model_builds_the_shared_sft_first(tmp_path, monkeypatch):
    """No --sft: the tiny model and the paper-data SFT (both steps) are built in the run folder, and the judge stage
    starts from that model; candidates are every checkpoint and the final model."""
    from robotxr1_cli.recipes.judge import JudgeConfig, run_tiny_judge

    monkeypatch.setenv("RXR_HOME", str(tmp_path / "home"))
    out = tmp_path / "judge"
    cfg = JudgeConfig(out=str(out), sft_short_steps=1, sft_steps=1, steps=3, save_every=2, windows=1, seeds=(0,),
                      grpo_decision_steps=1, validation_per_style=1, eval_windows=1, balance=False, calibrate_steps=0)
    run_tiny_judge(cfg, say=lambda s: None)
    res = json.loads((out / "results.json").read_text())
    assert res["sft"] == str(out / "upstream" / "sft") and (out / "upstream" / "sft" / "config.json").is_file()
    assert {"init-tiny", "sft upstream (short prompts)", "sft upstream (real prompts)"} <= set(res["times"])
    assert [d["step"] for d in res["stage_validation"]] == [2, 3]  # checkpoint-2 and the final model at step 3
    assert (out / "decision" / "sft" / "checkpoints" / "checkpoint-2" / "rxr_tiny.json").is_file()
    rows = [json.loads(x) for x in (out / "decision" / "sft_decision.jsonl").read_text().splitlines()]
    assert len(rows) == 8 and {r["role"] for r in rows} == {"decision"}  # one window x eight instructions
    assert [d["windows"] for d in res["decision"]] == [1, 1]
    assert not (out / "decision" / "calibrated").exists() and res["choice"]["stage"] == "judge"


def test_tiny_judge_refuses_bad_settings_before_it_trains(tmp_path):
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.recipes.judge import JudgeConfig

    for bad, says in ((dict(save_every=0), "--save-every"), (dict(seeds=()), "--seeds"),
                      (dict(reasoning="vibes"), "--reasoning"), (dict(validation_track="grand_tour"), "Grand Tour"),
                      (dict(sft=str(tmp_path)), "no model there"), (dict(balance=False), "add --balance"),
                      (dict(balance=True, calibrate_steps=10, calibrate_every=0), "--calibrate-every")):
        with pytest.raises(BadConfig, match=says):
            JudgeConfig(out=str(tmp_path / "j"), **bad).check()


def test_resume_keeps_only_what_finished_with_the_same_request(tmp_path):
    from pathlib import Path

    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.recipes.resume import STATE, Resume

    run, base = tmp_path / "run", tmp_path / "base"
    base.mkdir()
    (base / "config.json").write_text("{}")
    (base / "model.safetensors").write_bytes(b"\0" * 8)
    with pytest.raises(BadConfig, match="holds no tiny-judge run"):
        Resume(run, "tiny-judge", {"steps": 8}, "abc", enabled=True)
    first = Resume(run, "tiny-judge", {"steps": 8, "seeds": (0, 1)}, "abc", enabled=False)
    a = {"model": str(base), "out": str(run / "a"), "max_steps": 4}
    b = {"model": str(run / "a" / "checkpoints" / "checkpoint-2"), "out": str(run / "b"), "max_steps": 4}
    c = {"model": str(base), "out": str(run / "c"), "max_steps": 4}
    d = {"model": str(base), "out": str(run / "d"), "max_steps": 4}

    def finish(fields: dict) -> None:  # what the trainer writes last
        (Path(fields["out"]) / "rxr_train.json").write_text(json.dumps({"config": {**fields, "seed": 0}}))

    def save(fields: dict, step: int) -> Path:
        ck = Path(fields["out"]) / "checkpoints" / f"checkpoint-{step}"
        ck.mkdir(parents=True)
        (ck / "trainer_state.json").write_text(json.dumps({"global_step": step}))
        return ck

    assert [first.stage(k, f) for k, f in zip("abcd", (a, b, c, d))] == [a, b, c, d]
    finish(a), finish(b)  # a and b finished; c was cut off after its checkpoint at step 2, d after its last one
    ck = save(c, 2)
    save(d, 4)
    for settings, recipe, says in (({"steps": 9, "seeds": [0, 1]}, "tiny-judge", "other settings \\(steps\\)"),
                                   ({"steps": 8, "seeds": [0, 1]}, "tiny-pipeline", "not tiny-pipeline")):
        with pytest.raises(BadConfig, match=says):
            Resume(run, recipe, settings, "abc", enabled=True)
    state = json.loads((run / STATE).read_text())
    (run / STATE).write_text(json.dumps({**state, "source": "0" * 16}))
    with pytest.raises(BadConfig, match="started by other code \\(commit abc, this is def\\)"):
        Resume(run, "tiny-judge", {"steps": 8, "seeds": [0, 1]}, "def", enabled=True)
    assert json.loads((run / STATE).read_text())["source"] == "0" * 16  # a refused resume writes nothing
    (run / STATE).write_text(json.dumps(state))
    again = Resume(run, "tiny-judge", {"steps": 8, "seeds": [0, 1]}, "abc", enabled=True)  # a tuple reads back a list
    assert again.stage("a", a) is None and again.stage("b", b) is None  # finished, asked the same: kept
    assert again.stage("c", c) == {**c, "resume": True} and ck.is_dir()  # goes on from its checkpoint
    assert again.stage("d", d) == d and not (run / "d" / "checkpoints").exists()  # at max_steps: from the start
    assert again.summary() == {"resumed": True, "kept": ["a", "b"], "continued": ["c"]}
    # a stage asked something else trains again from the start, and so does what starts from it
    third = Resume(run, "tiny-judge", {"steps": 8, "seeds": [0, 1]}, "abc", enabled=True)
    assert third.stage("a", {**a, "max_steps": 5}) == {**a, "max_steps": 5}
    assert not (run / "a" / "rxr_train.json").exists()  # its earlier folder was cleared
    save(b, 2)
    assert third.stage("b", b) == b and not (run / "b" / "checkpoints").exists()
    assert third.kept == [] and third.continued == []
    # a run without --resume over a finished stage leaves nothing that a later --resume could keep
    finish(c)
    assert Resume(run, "tiny-judge", {"steps": 8, "seeds": [0, 1]}, "abc", enabled=False).stage("c", c) == c
    assert not (run / "c" / "rxr_train.json").exists()
    # the model a stage starts from trained again in place (an --sft folder, a run killed before this stage was
    # cleared): not kept
    finish(c)
    assert Resume(run, "tiny-judge", {"steps": 8, "seeds": [0, 1]}, "abc", enabled=True).stage("c", c) is None
    (base / "model.safetensors").write_bytes(b"\1" * 16)
    assert Resume(run, "tiny-judge", {"steps": 8, "seeds": [0, 1]}, "abc", enabled=True).stage("c", c) == c
