"""The language-model layer on the project's own tiny model: HF, GGUF (llama.cpp), grammar, retrieval."""

import pytest

from robotxr1_cli.env.behaviours import load_set
from robotxr1_cli.llm.backends.base import GenConfig
from robotxr1_cli.llm.parsing import parse_mpc
from robotxr1_cli.params import BY_NAME


@pytest.fixture(scope="module")
def hf(tiny_dir):
    from robotxr1_cli.llm.backends.hf import HFBackend

    return HFBackend(str(tiny_dir))


@pytest.fixture(scope="module")
def gguf16(tiny_f16):
    from robotxr1_cli.llm.backends.gguf import GGUFBackend

    b = GGUFBackend(tiny_f16)
    yield b
    b.close()


# ------------------------------------------------------------------ retrieval


def test_reversing_instruction_retrieves_reversing_memory(retriever_mpc):
    top = retriever_mpc.top_k("Reverse the car", 5)
    assert len(top) == 5
    assert top[0].startswith("Reversing")
    assert any("negative" in m for m in top[:2])


@pytest.mark.parametrize("query,first", [("Drive smoothly", "Smooth driving"), ("Maintain low jerk", "Low jerk"),
                                         ("Drive on the centerline", "Centerline driving")])
def test_retrieval_ranks_the_matching_memory_in_the_top_two(retriever_mpc, query, first):
    assert any(m.startswith(first) for m in retriever_mpc.top_k(query, 2))


def test_retrieval_cache_is_keyed_by_file_content(tmp_path, rxr_home, retriever_mpc):
    from robotxr1_cli.llm.rag import load_retriever

    class Counting:
        name = retriever_mpc.embedder.name

        def __init__(self):
            self.calls = 0

        def encode(self, texts):
            self.calls += 1
            return retriever_mpc.embedder.encode(texts)

    (tmp_path / "mpc_memories.md").write_text("# comment\nFirst memory about reversing.\n\nSecond memory about speed.\n")
    emb = Counting()
    r1 = load_retriever("mpc", tmp_path, emb)
    assert r1.memories == ["First memory about reversing.", "Second memory about speed."] and emb.calls == 1
    load_retriever("mpc", tmp_path, emb)
    assert emb.calls == 1  # served from the cache
    (tmp_path / "mpc_memories.md").write_text("Another memory.\n")
    assert load_retriever("mpc", tmp_path, emb).memories == ["Another memory."] and emb.calls == 2
    assert r1.top_k("x", 0) == []


def test_rag_k_zero_leaves_memories_out(hf):
    from robotxr1_cli.llm.roles import LLMOptions, MPCTuner

    t = MPCTuner(hf, LLMOptions(rag_k=0))
    msgs = t.messages(["Reverse the car"])[0]
    assert "Memories:" not in msgs[1]["content"] and "Reverse the car" in msgs[1]["content"]


def test_prompt_table_comes_from_the_schema():
    from robotxr1_cli.llm.prompts import mpc_messages

    user = mpc_messages("Drive smoothly")[1]["content"]
    for p in BY_NAME.values():
        assert f"| {p.name} | {p.low:g} | {p.high:g} | {p.default:g} |" in user


# ------------------------------------------------------------------ tokenizer + conversion


def test_llamacpp_tokenization_matches_hf_on_3000_strings(hf, gguf16):
    from robotxr1_cli.deploy.quantize import sample_strings

    strings = sample_strings(3000, seed=7)
    bad = [s for s in strings if hf.tok.encode(s, add_special_tokens=False) != gguf16.tokenize(s)]
    assert len(bad) == 0, bad[:3]


def test_f16_greedy_tokens_match_hf(hf, gguf16):
    from robotxr1_cli.llm.prompts import mpc_messages

    ids = hf.tok.encode(hf.render(mpc_messages("Drive at 2 m/s")), add_special_tokens=False)
    assert gguf16.tokenize(gguf16.render(mpc_messages("Drive at 2 m/s"))) == ids  # same chat template rendering
    want = hf.greedy_ids(ids, 64)
    got = []
    for t in gguf16.llm.generate(ids, top_k=1, temp=0.0, repeat_penalty=1.0, reset=True):
        got.append(int(t))
        if len(got) == 64:
            break
    assert got == want


def test_quantize_report_checks_itself(tmp_path, tiny_dir):
    from robotxr1_cli.deploy.quantize import run_quantize

    info = run_quantize(str(tiny_dir), tmp_path / "m.gguf", "q8_0")
    assert info["tensors"] == 4 * 12 + 2 and info["tied_embeddings"] is True
    assert info["check"]["tokenizer_mismatches"] == 0
    assert info["check"]["greedy_equal"] >= 16  # q8_0 stays close to the HF model
    assert (tmp_path / "m.gguf").stat().st_size < (tiny_dir / "model.safetensors").stat().st_size
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_quantize_rejects_bad_input(tmp_path, tiny_dir):
    from robotxr1_cli.deploy.quantize import run_quantize
    from robotxr1_cli.errors import BadConfig

    with pytest.raises(BadConfig, match="unknown --type"):
        run_quantize(str(tiny_dir), tmp_path / "m.gguf", "q3_weird")
    with pytest.raises(BadConfig, match="must end in .gguf"):
        run_quantize(str(tiny_dir), tmp_path / "m.bin", "f16")


# ------------------------------------------------------------------ backends


def test_hf_backend_batch(hf):
    from robotxr1_cli.llm.prompts import mpc_messages

    gens = hf.generate([mpc_messages("Drive smoothly"), mpc_messages("Reverse the car")], GenConfig(max_new_tokens=8))
    assert len(gens) == 2
    for g in gens:
        assert g.prompt_tokens > 100 and 0 < g.completion_tokens <= 8 and g.seconds > 0
    # left padding must not change a greedy answer: batch of two equals each alone
    alone = hf.generate([mpc_messages("Reverse the car")], GenConfig(max_new_tokens=8))[0]
    assert alone.text == gens[1].text


def test_q5_model_generates_on_long_prompts(tiny_q5):
    """Q5_K_M on prompts far longer than one token: the AMX crash path (use_extra_bufts) is handled."""
    from robotxr1_cli.llm.backends.gguf import GGUFBackend
    from robotxr1_cli.llm.prompts import mpc_messages

    b = GGUFBackend(tiny_q5)
    try:
        g = b.generate([mpc_messages("Drive smoothly")], GenConfig(max_new_tokens=16))[0]
        assert g.prompt_tokens > 300 and g.completion_tokens > 0
    finally:
        b.close()


def test_extra_bufts_switch(monkeypatch):
    from robotxr1_cli.llm.backends import gguf

    monkeypatch.setenv("RXR_LLAMA_EXTRA_BUFTS", "0")
    assert gguf.use_extra_bufts() is False
    monkeypatch.setenv("RXR_LLAMA_EXTRA_BUFTS", "1")
    assert gguf.use_extra_bufts() is True
    monkeypatch.delenv("RXR_LLAMA_EXTRA_BUFTS")
    assert gguf.use_extra_bufts() is (not gguf.cpu_has_amx())


def test_rxr_threads_sets_llama_and_torch_threads(monkeypatch, tiny_dir):
    """RXR_THREADS (the other-thread-count reruns) reaches both llama.cpp's and torch's thread count; bad values fall back."""
    import os

    import torch

    from robotxr1_cli.llm.backends import gguf
    from robotxr1_cli.llm.backends.hf import load_hf

    before = torch.get_num_threads()
    want = 3 if before != 3 else 2
    try:
        monkeypatch.setenv("RXR_THREADS", str(want))
        assert gguf.llm_threads() == want
        load_hf(str(tiny_dir))
        assert torch.get_num_threads() == want
        for bad in ("0", "-1", "two", ""):
            monkeypatch.setenv("RXR_THREADS", bad)
            assert gguf.llm_threads() == max(1, os.cpu_count() or 1)
    finally:
        torch.set_num_threads(before)


def test_grammar_gives_zero_extraction_failures_on_bprime(gguf16, retriever_mpc):
    from robotxr1_cli.llm.roles import LLMOptions, MPCTuner

    prompts = load_set("B'")
    with_g = MPCTuner(gguf16, LLMOptions(max_new_tokens=320), retriever=retriever_mpc)
    params = with_g.params_for_batch(prompts)
    assert len(params) == 20 and all(p is not None for p in params)
    for r in with_g.records:
        assert r["changes"] == []  # the grammar admits only in-range values of known names
    gguf16.grammar = False
    try:
        no_g = MPCTuner(gguf16, LLMOptions(max_new_tokens=320), retriever=retriever_mpc)
        failures = sum(p is None for p in no_g.params_for_batch(prompts))
    finally:
        gguf16.grammar = True
    assert failures > 0  # the untrained model cannot write the format on its own


def test_grammar_sampled_answers_always_parse_in_range(gguf16):
    from robotxr1_cli.llm.prompts import mpc_messages

    seen = set()
    for seed in range(12):
        g = gguf16.generate([mpc_messages("Drive fast")], GenConfig(max_new_tokens=300, temperature=1.5, seed=seed, role="mpc"))[0]
        r = parse_mpc(g.text)
        assert r.ok and r.changes == [], g.text[-200:]
        seen |= set(r.params)
    assert len(seen) >= 4  # sampling explores many names, all valid


@pytest.mark.parametrize("budget", [60, 160, 1200])
def test_grammar_leaves_the_reasoning_its_share_of_the_budget(gguf16, budget):
    # a budget under the answer's cap once left the reasoning a single token, so a trained model's
    # answers under the grammar bore no relation to its answers without it
    from robotxr1_cli.llm.backends.gguf import ANSWER_BUDGET, answer_reserve
    from robotxr1_cli.llm.prompts import mpc_messages

    reserve = answer_reserve(budget)
    assert reserve == min(ANSWER_BUDGET, budget // 4)
    g = gguf16.generate([mpc_messages("Drive fast")], GenConfig(max_new_tokens=budget, role="mpc"))[0]
    head = g.text[:g.text.index("<answer>")]
    # the untrained model never writes <answer> itself: it reasons until only the reserve is left
    assert len(gguf16.tokenize(head)) >= budget - reserve - 2
    assert g.completion_tokens <= budget


def test_answer_resumes_from_the_models_own_token_boundary(gguf16):
    # the tiny tokenizer joins the tag's '>' with what follows ('>new'); the answer must go on from the
    # model's own tokens and the grammar must start with the part of the tag they have not written yet
    from robotxr1_cli.llm.grammar import literal

    text = "So I set qn down to 0.</reasoning>\n<answer>new_mpc_params = {"
    toks = gguf16.tokenize(text)
    head = text[:text.index("<answer>") + len("<answer>")].encode()
    keep, upto = gguf16._tokens_within(toks, len(head))
    assert head.startswith(upto) and gguf16.llm.detokenize(keep, special=False) == upto
    assert len(keep) < len(toks) and len(head) - len(upto) < len(b"<answer>")
    lead = head[len(upto):].decode()
    for seed in range(4):
        out, _, _ = gguf16._run(gguf16.tokenize("x") + keep, 120, GenConfig(temperature=1.0, seed=seed, role="mpc"),
                                grammar=gguf16._grammar("mpc", lead))
        assert out.startswith(lead) and parse_mpc(upto.decode() + out).ok, out
    assert literal('a"b\\c\n') == '"a\\"b\\\\c\\n"'


def test_decision_grammar(gguf16):
    from robotxr1_cli.llm.parsing import parse_decision
    from robotxr1_cli.llm.prompts import decision_messages

    win = {"rate_hz": 10, "samples": [dict(s=1.0 * i, d=0.1, s_speed=2.0, d_speed=0.0, d_left=0.8, d_right=0.9) for i in range(5)]}
    g = gguf16.generate([decision_messages("Drive forward", win)], GenConfig(max_new_tokens=300, role="decision"))[0]
    assert parse_decision(g.text).ok


def test_bad_model_strings_fail_clearly(tmp_path):
    from robotxr1_cli.errors import BackendError
    from robotxr1_cli.llm.backends import load_backend

    with pytest.raises(BackendError, match="not found"):
        load_backend(str(tmp_path / "missing.gguf"))
    with pytest.raises(BackendError, match="not a folder, a hub id"):
        load_backend("defualt")
    with pytest.raises(BackendError, match="could not load 'nobody/none'"):
        load_backend("nobody/none")


def test_untied_embeddings_convert_exactly(tmp_path):
    """Qwen2.5-7B keeps a separate lm_head: the converter writes output.weight and greedy tokens still match."""
    from robotxr1_cli.deploy.quantize import run_quantize
    from robotxr1_cli.llm.tiny import TinySpec, build_tiny

    build_tiny(tmp_path / "untied", TinySpec(num_hidden_layers=2, tie_embeddings=False, seed=5))
    info = run_quantize(str(tmp_path / "untied"), tmp_path / "u.gguf", "f16")
    assert info["tied_embeddings"] is False and info["tensors"] == 2 * 12 + 3
    assert info["check"]["greedy_equal"] == info["check"]["greedy_tokens"]


def test_lora_adapter_is_merged_into_the_gguf(tmp_path, tiny_dir):
    import torch
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForCausalLM

    from robotxr1_cli.deploy.quantize import run_quantize
    from robotxr1_cli.llm.backends.gguf import GGUFBackend
    from robotxr1_cli.llm.backends.hf import HFBackend
    from robotxr1_cli.llm.prompts import mpc_messages

    torch.manual_seed(0)
    base = AutoModelForCausalLM.from_pretrained(tiny_dir)
    peft = get_peft_model(base, LoraConfig(r=8, lora_alpha=32, target_modules=["q_proj", "v_proj", "up_proj"],
                                           init_lora_weights=False))  # random B: the adapter changes the model
    peft.save_pretrained(tmp_path / "adapter")
    info = run_quantize(str(tiny_dir), tmp_path / "merged.gguf", "f16", adapter=str(tmp_path / "adapter"))
    assert info["check"]["greedy_equal"] == info["check"]["greedy_tokens"]
    with_adapter = HFBackend(str(tiny_dir), adapter=str(tmp_path / "adapter"))
    plain = HFBackend(str(tiny_dir))
    ids = plain.tok.encode(plain.render(mpc_messages("Drive smoothly")), add_special_tokens=False)
    want = with_adapter.greedy_ids(ids, 24)
    assert want != plain.greedy_ids(ids, 24)  # the adapter matters
    g = GGUFBackend(tmp_path / "merged.gguf")
    try:
        got = []
        for t in g.llm.generate(ids, top_k=1, temp=0.0, repeat_penalty=1.0, reset=True):
            got.append(int(t))
            if len(got) == 24:
                break
    finally:
        g.close()
    assert got == want
