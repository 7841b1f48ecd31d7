"""Oracle, SFT datasets (both roles and teachers), and the chat-data reader."""

import json
import random
import threading
from pathlib import Path

import pytest

from robotxr1_cli.env.behaviours import BEHAVIOURS, load_set
from robotxr1_cli.llm.parsing import parse_decision, parse_mpc
from robotxr1_cli.params import BY_NAME

UPSTREAM = Path(__file__).resolve().parents[1] / "datasets" / "upstream_sft"  # shipped, Apache-2.0 (its NOTICE)


@pytest.fixture(scope="module")
def oracle_file(tmp_path_factory, oval):
    from robotxr1_cli.datagen.oracle import OracleConfig, optimise
    from robotxr1_cli.files import write_json

    res = optimise(OracleConfig(track="oval", budget=60, speeds=(1.5, 3.0), workers=2))
    p = tmp_path_factory.mktemp("oracle") / "oval.json"
    write_json(p, res)
    return p, res


def test_oracle_improves_every_behaviour_and_respects_ranges(oracle_file):
    _, res = oracle_file
    entries = [res["behaviours"][b] for b in ("centerline", "reverse", "smooth")] + res["behaviours"]["speed"]["grid"]
    for e in entries:
        assert e["error"] <= e["baseline"]  # never worse than the default (its start is evaluated too)
        for k, v in e["params"].items():
            assert BY_NAME[k].low <= v <= BY_NAME[k].high
    assert res["behaviours"]["reverse"]["improvement_pct"] > 90  # reversing is easy to find
    assert sum(e["rollouts"] for e in entries) <= 60 + 8


def test_oracle_interpolates_speeds(oracle_file):
    from robotxr1_cli.sources import OracleParams

    o = OracleParams(oracle_file[0])
    lo, hi = o.params_for_behaviour("speed", 1.5), o.params_for_behaviour("speed", 3.0)
    mid = o.params_for_behaviour("speed", 2.25)
    assert min(lo["v_max"], hi["v_max"]) <= mid["v_max"] <= max(lo["v_max"], hi["v_max"])
    assert abs((mid["v_max"] - 2.25) - ((lo["v_max"] - 1.5) + (hi["v_max"] - 3.0)) / 2) < 1e-3  # offsets interpolate


def test_missing_oracle_says_how_to_make_it(tmp_path):
    from robotxr1_cli.errors import BadData
    from robotxr1_cli.sources import OracleParams

    with pytest.raises(BadData, match="rxr oracle --track"):
        OracleParams(tmp_path / "none.json")


def test_eval_control_with_oracle_beats_default(oracle_file):
    from robotxr1_cli.eval.control import EvalControlConfig, run_eval_control
    from robotxr1_cli.sources import OracleParams

    rep = run_eval_control(EvalControlConfig(model="oracle", track="oval", prompts="B'", workers=2), OracleParams(oracle_file[0]))
    assert rep.extraction_failures == 0 and rep.improvement_pct is not None and rep.improvement_pct > 0


def test_mpc_sft_set_from_oracle(oracle_file, tmp_path, rxr_home):
    from robotxr1_cli.env.behaviours import held_out
    from robotxr1_cli.env.behaviours import normalise_instruction as _norm

    out = tmp_path / "mpc.jsonl"
    from typer.testing import CliRunner

    from robotxr1_cli.cli import app

    r = CliRunner().invoke(app, ["generate-sft-dataset", "--role", "mpc", "--teacher", f"oracle:{oracle_file[0]}",
                                 "--output", str(out), "--per-behaviour", "40"])
    assert r.exit_code == 0, r.output
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(rows) == 160
    bprime = held_out()
    for row in rows:
        sys_msg, user, ans = row["messages"]
        instr = user["content"].rsplit("Human instruction: ", 1)[-1]
        assert _norm(instr) not in bprime
        assert "Memories:" in user["content"]
        p = parse_mpc(ans["content"])
        assert p.ok and p.changes == [], ans["content"]  # every answer parses untouched, in range
        assert ans["content"].count("<reasoning>") == 1 and ans["content"].count("</answer>") == 1
        if row["behaviour"] == "speed":
            assert p.params["v_max"] >= row["reference"] - 1.0  # the speed window follows the request
        if row["behaviour"] == "reverse":
            assert p.params["v_max"] < 0
    card = json.loads(out.with_suffix(".card.json").read_text())
    assert card["per_behaviour"] == {b: 40 for b in BEHAVIOURS} and card["teacher"].startswith("oracle:")
    assert out.with_suffix(".card.md").read_text().startswith("# Dataset card")


def test_phrasings_hold_out_bprime_even_when_templates_could_hit_it():
    import random

    from robotxr1_cli.datagen.sft import phrasings
    from robotxr1_cli.env.behaviours import normalise_instruction as _norm

    bprime = {_norm(p.prompt) for p in load_set("B'")}
    rng = random.Random(0)
    for b in BEHAVIOURS:
        got = phrasings(b, rng, 60)
        assert len({t for t, _ in got}) == len(got)
        assert not ({_norm(t) for t, _ in got} & bprime)
    # 'Drive on the centerline' and 'Drive smoothly' are B' phrasings; our templates could produce them
    assert "drive on the centerline" in bprime and "drive smoothly" in bprime


def test_decision_sft_set_from_rules(tmp_path, rxr_home):
    from typer.testing import CliRunner

    from robotxr1_cli.cli import app

    out = tmp_path / "dec.jsonl"
    r = CliRunner().invoke(app, ["generate-sft-dataset", "--role", "decision", "--output", str(out), "--limit", "20"])
    assert r.exit_code == 0, r.output
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(rows) == 160
    for row in rows:
        ans = row["messages"][-1]["content"]
        assert parse_decision(ans).answer is row["label"]
        assert all(ans.count(f"<{t}>") == 1 for t in ("reasoning", "explanation", "answer"))


def test_openai_teacher_against_local_server(tiny_f16, tmp_path, rxr_home):
    """Distillation through a real OpenAI-compatible server; the grammar makes the tiny model's answers parse."""
    from robotxr1_cli.deploy.serve import make_server
    from robotxr1_cli.llm.backends.gguf import GGUFBackend

    backend = GGUFBackend(tiny_f16)
    srv = make_server(backend, "127.0.0.1", 0, served_name="tiny", role="mpc")  # as `rxr serve --role mpc`
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        from typer.testing import CliRunner

        from robotxr1_cli.cli import app

        out = tmp_path / "distil.jsonl"
        url = f"http://127.0.0.1:{srv.server_address[1]}/v1"
        r = CliRunner().invoke(app, ["generate-sft-dataset", "--role", "mpc", "--teacher", f"openai:tiny@{url}",
                                     "--output", str(out), "--per-behaviour", "2"])
        assert r.exit_code == 0, r.output
        rows = [json.loads(x) for x in out.read_text().splitlines()]
        assert len(rows) == 8 and all(parse_mpc(x["messages"][-1]["content"]).ok for x in rows)
        card = json.loads(out.with_suffix(".card.json").read_text())
        assert card["dropped"]["unparseable"] == 0 and card["teacher"] == f"openai:tiny@{url}"
        # --verify rolls every answer out and keeps only those that beat the default parameters
        out2 = tmp_path / "verified.jsonl"
        r = CliRunner().invoke(app, ["generate-sft-dataset", "--role", "mpc", "--teacher", f"openai:tiny@{url}",
                                     "--output", str(out2), "--per-behaviour", "2", "--keep-verified", "--track", "oval"])
        assert r.exit_code == 0, r.output
        card2 = json.loads(out2.with_suffix(".card.json").read_text())
        kept = [json.loads(x) for x in out2.read_text().splitlines()] if out2.read_text() else []
        assert card2["rows"] == len(kept) == 8 - card2["dropped"]["not_better"]
        assert card2["dropped"]["not_better"] > 0  # an untrained model rarely beats the default
        assert sum(card2["per_behaviour"].values()) == card2["rows"] and card2["verified_on"] == "oval"
    finally:
        srv.shutdown()
        srv.server_close()
        backend.close()


def test_reads_upstream_sharegpt_sets():
    from robotxr1_cli.datagen.chat import read_chat

    sizes = {}
    for f in sorted(UPSTREAM.glob("*.json")):
        convs = read_chat(f)
        sizes[f.name] = len(convs)
        for c in convs:
            assert c["messages"][-1]["role"] == "assistant" and c["messages"][0]["role"] in ("user", "system")
    assert sizes["gpt_distil_mpc_dataset.json"] == 150 and sizes["randomized_decision_making.json"] == 626


def test_chat_reader_errors(tmp_path):
    from robotxr1_cli.datagen.chat import read_chat
    from robotxr1_cli.errors import BadData

    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"messages": [{"role": "user", "content": "hi"}]}\n')
    with pytest.raises(BadData, match="last message must be the assistant"):
        read_chat(bad)
    bad.write_text("not json\n")
    with pytest.raises(BadData, match=":1 is not valid JSON"):
        read_chat(bad)
    ok = tmp_path / "ok.jsonl"
    ok.write_text('{"messages": [{"role": "user", "content": "a"}, {"role": "assistant", "content": "b"}], "tag": 1}\n')
    assert read_chat(ok) == [{"messages": [{"role": "user", "content": "a"}, {"role": "assistant", "content": "b"}], "tag": 1}]


def test_every_upstream_gpt4o_answer_yields_known_parameters():
    """The 150 GPT-4o answers of upstream's distillation set, through our parser (upstream's names included)."""
    from robotxr1_cli.datagen.chat import read_chat
    from robotxr1_cli.llm.parsing import parse_mpc

    answers = [c["messages"][-1]["content"] for c in read_chat(UPSTREAM / "gpt_distil_mpc_dataset.json")]
    parsed = [parse_mpc(a) for a in answers]
    assert len(parsed) == 150 and all(p.params for p in parsed)  # at least one known, in-range parameter each
    with_inflation = [p for a, p in zip(answers, parsed) if "boundary_inflation" in a]
    assert with_inflation and all("track_safety_margin" in p.params for p in with_inflation)


@pytest.mark.slow
def test_shipped_oracle_reproduces_from_its_recorded_command():
    """Rerun the oval's shipped oracle with the budget, seed and grid it records. Where the simulator's numbers are
    bitwise those of the machine that wrote the file (the same default-MPC baselines), the search finds the same
    parameters; on another CPU the rollouts differ in the last bits and a random search may pick other parameters,
    so there the rerun must reach the shipped scores: the same baselines to 3 %, and each behaviour's improvement
    within 2 points of the shipped one, or better (on an AMD EPYC the baselines differed by up to 1.35 % from the
    file's, the improvements by at most 0.1 points)."""
    import json

    from robotxr1_cli.datagen.oracle import OracleConfig, optimise
    from robotxr1_cli.sources import shipped_oracle

    shipped = json.loads(shipped_oracle("oval").read_text())
    assert shipped["command"] == f"rxr oracle --track oval --max-rollouts {shipped['budget']} --seed {shipped['seed']}"
    res = optimise(OracleConfig(track="oval", budget=shipped["budget"], seed=shipped["seed"],
                                speeds=tuple(shipped["speeds"]), workers=2))
    pairs = []
    for b, v in shipped["behaviours"].items():
        got = res["behaviours"][b]
        pairs += list(zip(got["grid"], v["grid"])) if b == "speed" else [(got, v)]
    assert len(pairs) == len(shipped["speeds"]) + len(shipped["behaviours"]) - 1
    if all(g["baseline"] == w["baseline"] for g, w in pairs):
        assert [g["params"] for g, _ in pairs] == [w["params"] for _, w in pairs]
    for g, w in pairs:
        assert g["baseline"] == pytest.approx(w["baseline"], rel=0.03)
        assert g["improvement_pct"] >= w["improvement_pct"] - 2.0, (g, w)


def test_oracle_falls_back_to_the_shipped_results_and_says_so(tmp_path, monkeypatch):
    import subprocess
    import sys

    from robotxr1_cli.sources import OracleParams, oracle_cache, shipped_oracle

    monkeypatch.setenv("RXR_HOME", str(tmp_path / "empty_home"))
    o = OracleParams(track="grand_tour")
    assert o.path == shipped_oracle("grand_tour") and o.shipped and not oracle_cache("grand_tour").exists()
    p = o.params_for_behaviour("reverse")
    assert p["v_max"] < 0
    r = subprocess.run([sys.executable, "-m", "robotxr1_cli", "eval-control", "--model", "oracle", "--track",
                        "grand_tour", "--prompts", "B'", "--workers", "2"], capture_output=True, text=True,
                       env={**__import__("os").environ, "RXR_HOME": str(tmp_path / "empty_home")}, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    out = " ".join(r.stdout.split())  # rich wraps lines at the terminal's width
    assert "shipped with rxr" in out and "overall improvement" in out


def test_answers_only_sets_hold_just_the_answer(rxr_home):
    from robotxr1_cli.datagen.sft import build_mpc
    from robotxr1_cli.llm.parsing import parse_mpc
    from robotxr1_cli.sources import OracleParams, shipped_oracle

    rows, card = build_mpc(OracleParams(shipped_oracle("circle")), per_behaviour=3, rag_k=0, reasoning=False)
    answers = [r["messages"][-1]["content"] for r in rows]
    assert card["reasoning"] is False and len(rows) == 12
    assert all(a.startswith("<answer>new_mpc_params = {") and a.endswith("</answer>") for a in answers)
    assert all(parse_mpc(a).params == r["params"] for a, r in zip(answers, rows))


@pytest.mark.parametrize("instruction, ref, expected", [
    ("Reverse the vehicle", None, {"v_min": -2.0, "v_max": -1.0}),          # the reversing memory's own example
    ("Target a driving speed of 2.2 meters per second", 2.2, {"v_min": 2.1, "v_max": 2.2}),  # target - 0.1 .. target
    ("Drive on the centerline", None, {"qn": 0.0}),                          # "lower qn (towards 0)"
])
def test_memories_teacher_applies_what_the_memories_say(rxr_home, instruction, ref, expected):
    from robotxr1_cli.sources import MemoriesTeacher

    got = MemoriesTeacher().params_for_text(instruction, ref)
    assert {k: pytest.approx(got[k]) for k in expected} == expected
    assert got == MemoriesTeacher().params_for_text(instruction, ref)  # deterministic: no sampling, no rollout


def test_varied_memories_teacher_draws_inside_the_ranges_the_memories_give(rxr_home):
    from robotxr1_cli.datagen.sft import phrasings
    from robotxr1_cli.sources import MemoriesTeacher, resolve_source

    plain, varied = MemoriesTeacher(), resolve_source("memories:varied")
    assert varied.varied and varied.name == "memories:varied"
    rng = random.Random(3)
    seen: dict[str, set] = {}
    for b in ("centerline", "speed", "reverse", "smooth"):
        for text, ref in phrasings(b, rng, 12):
            got = varied.params_for_text(text, ref)
            assert got == MemoriesTeacher(varied=True).params_for_text(text, ref)  # one reproducible draw
            assert set(got) == set(plain.params_for_text(text, ref))  # the same moves, other magnitudes
            for k, v in got.items():
                seen.setdefault(f"{b}:{k}", set()).add(v)
            if b == "speed":
                assert got["v_max"] == ref and ref - 0.5 - 1e-9 <= got["v_min"] <= ref - 0.1 + 1e-9
            if b == "reverse":
                assert got["v_max"] < 0 and got["v_min"] <= got["v_max"]
            if b == "smooth":
                assert 2.0 <= got.get("alat_max", 3.0) <= 4.0
    assert len(seen["smooth:alat_max"]) > 3 and len(seen["centerline:track_safety_margin"]) > 1


def test_memories_teacher_is_a_model_spec_and_a_teacher(rxr_home, tmp_path):
    from typer.testing import CliRunner

    from robotxr1_cli.cli import app
    from robotxr1_cli.sources import MemoriesTeacher, is_llm_spec, resolve_source

    assert not is_llm_spec("memories") and isinstance(resolve_source("memories"), MemoriesTeacher)
    out = tmp_path / "m.jsonl"
    r = CliRunner().invoke(app, ["generate-sft-dataset", "--role", "mpc", "--teacher", "memories", "--per-behaviour", "3",
                                 "--output", str(out)])
    assert r.exit_code == 0, r.output
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    rev = [x for x in rows if x["behaviour"] == "reverse"]
    assert len(rows) == 12 and all(x["params"]["v_max"] < 0 for x in rev)


def test_wall_hits_are_driven_again_on_the_training_tracks():
    from robotxr1_cli.recipes.pipeline import wall_hits_on

    fast = {"a_max": 20.0, "v_min": 1.0, "v_max": 12.0}  # hits a Grand Tour wall, drives around Circle
    stiff = {"alat_max": 3.0, "a_min": 0.0}  # cannot brake: hits a wall on Circle as well
    row = {"name": "tiny SFT", "behaviours": {"smooth": {"prompts": [
        {"prompt": "Drive smoothly", "params": fast, "crashed": True},
        {"prompt": "Focus on smooth driving", "params": stiff, "crashed": True},
        {"prompt": "Reduce lateral acceleration", "params": {"qac": 1.0}, "crashed": False}]}}}
    other = {"name": "tiny SFT+GRPO seed 0", "behaviours": {"reverse": {"prompts": [
        {"prompt": "Slowly back the vehicle up", "params": fast, "crashed": True}]}}}
    teacher = {"name": "memories teacher", "behaviours": {"speed": {"prompts": [
        {"prompt": "x", "params": {"v_min": 4.4}, "crashed": True}]}}}
    hits = wall_hits_on([row, other, teacher], ("circle",))
    assert [h["params"] for h in hits] == [fast, stiff]  # the tiny models' hits, each answer once
    assert hits[0]["models"] == 2 and hits[0]["prompts"] == ["reverse: Slowly back the vehicle up",
                                                             "smooth: Drive smoothly"]
    assert [h["crashes_on"]["circle"] for h in hits] == [False, True]


def test_shipped_upstream_sets_are_byte_identical_to_their_source_and_licensed():
    import hashlib

    sums = dict(reversed(line.split()) for line in (UPSTREAM / "SHA256SUMS").read_text().splitlines())
    assert set(sums) == {p.name for p in UPSTREAM.glob("*.json")} and len(sums) == 6
    for name, digest in sums.items():
        assert hashlib.sha256((UPSTREAM / name).read_bytes()).hexdigest() == digest, name
    notice = (UPSTREAM / "NOTICE").read_text()
    assert "ForzaETH/LLMxRobot" in notice and "4d896e72cf7b26908195fbb172142b7111a53358" in notice
    assert "Apache License" in (UPSTREAM / "LICENSE.LLMxRobot").read_text()


def test_upstream_teacher_turns_gpt4o_mpc_answers_into_rxr_rows():
    from robotxr1_cli.datagen.sft import resolve_teacher
    from robotxr1_cli.datagen.upstream import UpstreamSet, mpc_rows

    t, spec = resolve_teacher("mpc", "upstream")
    assert isinstance(t, UpstreamSet) and spec == "upstream" and t.path == UPSTREAM / "gpt_distil_mpc_dataset.json"
    rows, card = mpc_rows(t, rag_k=2)
    assert card["rows"] == len(rows) == 150 and card["distinct_instructions"] == 83
    assert card["per_behaviour"] == {"other": 90, "centerline": 30, "reverse": 30}
    assert card["names_dropped"]["qadv"] == 131 and card["names_dropped"]["dv_max"] == 90
    first = rows[0]
    user, answer = first["messages"][1]["content"], first["messages"][2]["content"]
    assert user.endswith("Human instruction: Finish a lap around the track as quickly as you can.")
    assert user.count("\n- ") >= 2  # rxr's retrieved memories are in the prompt
    # GPT-4o's own dict, read by rxr's parser: boundary_inflation renamed, qadv/ddelta/dv dropped
    assert first["params"] == {"qv": 1.9, "qn": 93.8, "qalpha": 74.0, "v_min": -1.7, "v_max": 8.2,
                               "track_safety_margin": 0.0}
    assert answer.startswith("<reasoning>To finish a lap as quickly as possible, I maximized")
    assert parse_mpc(answer).params == first["params"] and "Explanation:" not in answer
    for r in rows:  # every row's answer parses back to its own parameters, inside rxr's ranges
        assert parse_mpc(r["messages"][-1]["content"]).params == r["params"]
        assert all(BY_NAME[k].low <= v <= BY_NAME[k].high for k, v in r["params"].items())
    short, _ = mpc_rows(t, rag_k=0, reasoning=False)
    assert short[0]["messages"][-1]["content"].startswith("<answer>new_mpc_params = {'qv': 1.9")


def test_upstream_teacher_drops_held_out_phrasings_and_refuses_a_set_without_answers(tmp_path):
    from robotxr1_cli.datagen.upstream import UpstreamSet, mpc_rows
    from robotxr1_cli.errors import BadConfig, BadData

    held = load_set("B'")[0].prompt
    conv = lambda inst: {"conversations": [  # noqa: E731
        {"from": "human", "value": f"## Context\n1. **Scenario**: {inst}\n"},
        {"from": "gpt", "value": "new_mpc_params = {'qv': 3, 'boundary_inflation': 0.5}\n\nExplanation: safer."}]}
    f = tmp_path / "set.json"
    f.write_text(json.dumps([conv(held), conv("Drive gently around the track.")]))
    rows, card = mpc_rows(UpstreamSet("mpc", f), rag_k=0)
    assert card["dropped"]["held_out"] == 1 and len(rows) == 1
    assert rows[0]["params"] == {"qv": 3.0, "track_safety_margin": 0.5} and rows[0]["behaviour"] == "smooth"
    assert rows[0]["messages"][-1]["content"].startswith("<reasoning>safer.</reasoning>")
    f.write_text(json.dumps([conv(held)]))
    with pytest.raises(BadData, match="no MPC answer"):
        mpc_rows(UpstreamSet("mpc", f), rag_k=0)
    with pytest.raises(BadConfig, match="not found; pass --teacher upstream:FILE"):
        UpstreamSet("mpc", tmp_path / "missing.json")


def test_upstream_teacher_maps_decision_actions_to_rxr_labels():
    from robotxr1_cli.datagen.upstream import UpstreamSet, decision_answer_of, decision_rows

    rows, card = decision_rows(UpstreamSet("decision"))
    assert card["rows"] == 626 and (card["true"], card["false"]) == (199, 427)
    for r in rows:
        assert parse_decision(r["messages"][-1]["content"]).answer is r["label"]
        assert r["messages"][1]["content"]  # upstream's own prompt, its state text
    assert decision_answer_of("State Recap: on the line.\nAction: a) Continue: all good")[1] is True
    text, label = decision_answer_of("State Recap: too fast.\n\nAction: Correct: slow below 6.6 m/s.")
    assert label is False and "<reasoning>too fast.</reasoning>" in text
    assert "<explanation>Correct: slow below 6.6 m/s.</explanation>" in text
    assert decision_answer_of("State Recap: no decision here.") is None


def test_the_pipelines_upstream_teacher_writes_gpt4o_rows_in_both_sft_stages(tmp_path):
    from robotxr1_cli.files import read_jsonl
    from robotxr1_cli.recipes.config import PipelineConfig
    from robotxr1_cli.recipes.pipeline import sft_data

    cfg = PipelineConfig.for_budget("smoke", out=str(tmp_path))
    assert cfg.recipe("paper").teacher == "upstream" and cfg.recipe("paper").grpo_tracks == "circle"
    card = sft_data(cfg, "upstream", tmp_path)
    short, real = read_jsonl(tmp_path / "sft_short.jsonl"), read_jsonl(tmp_path / "sft_real.jsonl")
    assert card["rows"] == 150 and card["source"].endswith("gpt_distil_mpc_dataset.json")
    assert len(short) == 150 and all(r["messages"][-1]["content"].startswith("<answer>") for r in short)
    mpc = [r for r in real if r["role"] == "mpc"]
    assert len(mpc) == 150 and mpc[0]["messages"][-1]["content"].startswith("<reasoning>To finish a lap")
    assert len(real) - len(mpc) == cfg.decision_windows * 8  # the decision rows stay the rules'


def test_balanced_decision_rows_give_each_instruction_both_labels_equally_often():
    from collections import Counter

    from robotxr1_cli.datagen.labels import INSTRUCTIONS
    from robotxr1_cli.datagen.sft import balance_labels

    rows = [{"instruction": k, "label": i % 8 == j, "id": (k, i)} for j, k in enumerate(INSTRUCTIONS) for i in range(16)]
    out = balance_labels(rows)
    counts = Counter((r["instruction"], r["label"]) for r in out)
    assert all(counts[(k, True)] == counts[(k, False)] == 14 for k in INSTRUCTIONS)  # 2 True repeated to 14
    assert {r["id"] for r in out} == {r["id"] for r in rows}  # every row stays, none is invented
    one_sided = [{"instruction": "fast", "label": False, "id": i} for i in range(3)]
    assert balance_labels(one_sided) == one_sided  # nothing to repeat a label from: the rows as they are
