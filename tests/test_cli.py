import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from robotxr1_cli.cli import app

runner = CliRunner()


def test_tracks_list_and_show(tmp_path):
    r = runner.invoke(app, ["tracks", "list"])
    assert r.exit_code == 0 and "oval" in r.output
    png = tmp_path / "oval.png"
    r = runner.invoke(app, ["tracks", "show", "oval", "--plot", str(png)])
    assert r.exit_code == 0 and "raceline_m" in r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tracks_generate_and_import(tmp_path):
    r = runner.invoke(app, ["tracks", "generate", "--name", "small", "--straight", "4", "--radius", "2", "--width", "2", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    f = tmp_path / "small" / "global_waypoints.json"
    r = runner.invoke(app, ["tracks", "import", str(f), "--name", "copy", "--dest", str(tmp_path / "lib")])
    assert r.exit_code == 0 and (tmp_path / "lib" / "copy" / "global_waypoints.json").is_file()


def _rxr(*args):
    return subprocess.run([sys.executable, "-m", "robotxr1_cli", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("args, message", [
    (["tracks", "show", "nowhere"], "rxr tracks import"),                       # missing track: how to import
    (["eval-control", "--model", "gpt-9"], "--model 'gpt-9' is not a folder"),  # unknown model names the options
    (["eval-control", "--model", "params:/no/such.json"], "not found"),
    (["tracks", "generate", "--width", "9", "--radius", "2", "--out", "/tmp"], "too wide"),
])
def test_errors_are_one_red_line_and_exit_1(args, message):
    p = _rxr(*args)
    assert p.returncode == 1
    assert message in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_tiny_pipeline_refuses_an_unknown_training_track_before_it_trains(tmp_path):
    p = _rxr("tiny-pipeline", "--out", str(tmp_path / "p"), "--grpo-tracks", "circle,nowhere")
    assert p.returncode == 1 and "track 'nowhere' not found" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "p").exists()  # nothing written, nothing trained
    for args, says in ((("--grpo-tracks", "circle,grand_tour"), "trains on the Grand Tour or a validation track"),
                       (("--grpo-tracks", "family:mixed:1:100"), "trains on the Grand Tour or a validation track"),
                       (("--recipes", "paper,mine"), "use paper, rxr or both"),
                       (("--seeds", "0,x"), "must be comma-separated integers"),
                       (("--budget", "week"), "unknown budget 'week'"),
                       (("--teacher", "default"), "--teacher 'default': use upstream, memories"),
                       (("--validation-tracks", "grand_tour"), "the Grand Tour is B'"),
                       (("--validation-tracks", "nowhere"), "track 'nowhere' not found"),
                       (("--decision-reasoning", "vibes"), "--decision-reasoning 'vibes': use one of rules")):
        p = _rxr("tiny-pipeline", "--out", str(tmp_path / "p"), *args)
        assert p.returncode == 1 and says in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)
        assert not (tmp_path / "p").exists()


def test_bad_params_file(tmp_path):
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"speed": {"v_max": 42}}))
    p = _rxr("eval-control", "--model", f"params:{f}", "--track", "oval")
    assert p.returncode == 1 and "outside its range" in p.stderr
    f.write_text(json.dumps({"speed": {"vmax": "fast"}}))
    p = _rxr("eval-control", "--model", f"params:{f}", "--track", "oval")
    assert p.returncode == 1 and "did you mean 'v_max'" in p.stderr


def test_usage_error_exit_2():
    assert _rxr("eval-control", "--workers", "x").returncode == 2


def test_eval_control_on_oval_writes_json_csv_and_plots(tmp_path):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"speed": {"v_min": "ref-1.5", "v_max": "ref"}, "reverse": {"v_min": -2, "v_max": -1}}))
    js, cs, pl = tmp_path / "r.json", tmp_path / "r.csv", tmp_path / "plots"
    r = runner.invoke(app, ["eval-control", "--model", f"params:{params}", "--track", "oval", "--workers", "2",
                            "--json", str(js), "--csv", str(cs), "--plot", str(pl)])
    assert r.exit_code == 0, r.output
    rep = json.loads(js.read_text())
    assert set(rep) >= {"track", "model", "improvement_pct", "extraction_failures", "wall_seconds", "behaviours"}
    assert set(rep["behaviours"]) == {"centerline", "speed", "reverse", "smooth"}
    b = rep["behaviours"]["reverse"]
    assert set(b) >= {"metric", "baseline", "error", "improvement_pct", "failures", "prompts"}
    assert b["improvement_pct"] > 90 and len(b["prompts"]) == 5
    assert set(b["prompts"][0]) == {"prompt", "reference", "baseline", "error", "improvement_pct", "params", "crashed",
                                    "contacts"}
    assert rep["protocol"] == "paper" and b["wall_hits"] == 0
    assert rep["behaviours"]["centerline"]["improvement_pct"] == 0.0  # no params given: the default
    assert rep["behaviours"]["speed"]["prompts"][0]["params"] == {"v_min": 2.0, "v_max": 3.5}
    assert len(cs.read_text().strip().splitlines()) == 21
    assert sorted(p.name for p in pl.iterdir()) == ["centerline.png", "reverse.png", "smooth.png", "speed.png"]
    assert "overall improvement" in r.output


@pytest.mark.slow
def test_bench_sim_json(tmp_path, grand_tour):
    out = tmp_path / "b.json"
    r = runner.invoke(app, ["bench", "sim", "--workers", "2", "--json", str(out)])
    assert r.exit_code == 0, r.output
    b = json.loads(out.read_text())
    for k in ("mpc_solve_ms_median", "mpc_solve_ms_p95", "solver_failures", "realtime_factor", "rollout_wall_s", "rollouts_per_s", "workers"):
        assert k in b
    rw = b["rollout_wall_s"]  # printed to 1 ms: 25 s over it moves by up to 25 * 0.0005 / rw^2, the factor by 0.05
    assert b["realtime_factor"] == pytest.approx(25.0 / rw, abs=0.051 + 25.0 * 0.0005 / ((rw - 0.0005) * rw))
    assert b["qp_solver_path"] == "hpipm direct" or b["qp_solver_path"].startswith("hpipm conic (")
    assert b["twin_check_sim_s"] > 10 and b["twin_check_m"] > 76  # past the end of the next lap, or 30 s
    assert 0 < b["twin_check_s_per_lap"] <= b["twin_check_s"]
    assert 0 < b["twin_reject_ahead_s"] < b["twin_check_sim_s"] and b["twin_reject_check_s"] < b["twin_check_s"]


def test_eval_control_drives_a_file_of_answers_and_counts_wall_hits_per_instruction(tmp_path):
    """ShareGPT answers in upstream's prompt layout: each is parsed, driven once, and its wall hit counted."""
    def item(scenario, answer):
        prompt = f"## Context\n        1. **Scenario**: {scenario}\n        2. **Base Memory**: ..."
        return {"conversations": [{"from": "human", "value": prompt}, {"from": "gpt", "value": answer}]}

    crash = "new_mpc_params = {'qn': 0, 'qalpha': 0, 'v_min': 5, 'qadv': 6.9}"  # crashes on the oval after 0.65 s
    reverse = "new_mpc_params = {'v_min': -2, 'v_max': -1}"
    data = [item("Steer clear of the walls.", crash), item("Steer clear of the walls.", "new_mpc_params = {'v_max': 4}"),
            item("Reverse the car along the track.", reverse), item("Drive fast.", "I would rather not.")]
    f = tmp_path / "answers.json"
    f.write_text(json.dumps(data))
    js = tmp_path / "driven.json"
    r = runner.invoke(app, ["eval-control", "--answers", str(f), "--track", "oval", "--protocol", "train", "--workers", "1",
                            "--json", str(js), "--csv", str(tmp_path / "driven.csv")])
    assert r.exit_code == 0, r.output
    rep = json.loads(js.read_text())
    assert (rep["answers"], rep["wall_hits"], rep["unparsed"], rep["rollouts"]) == (4, 1, 1, 4)  # 3 sets + the default
    walls = next(x for x in rep["per_instruction"] if x["instruction"] == "Steer clear of the walls.")
    assert (walls["answers"], walls["wall_hits"], walls["behaviour"]) == (2, 1, "centerline")
    assert rep["per_instruction"][0]["wall_hits"] == 1  # most hits first
    rev = next(x for x in rep["per_instruction"] if x["behaviour"] == "reverse")
    assert rev["mean_improvement_pct"] > 90  # scored by E_R against the default's drive
    assert "qadv" not in json.dumps(rep["driven"][0]["params"])  # upstream-only names dropped by the parser
    assert rep["driven"][3]["params"] is None and rep["driven"][3]["parse_error"]
    assert (tmp_path / "driven.csv").read_text().count("\n") == 5
    # --verify: the twin rejects the crashing answer; with the defaults in its place no answer hits a wall
    r = runner.invoke(app, ["eval-control", "--answers", str(f), "--track", "oval", "--protocol", "train", "--workers", "1",
                            "--verify", "--json", str(js)])
    assert r.exit_code == 0, r.output
    rep = json.loads(js.read_text())
    assert (rep["wall_hits"], rep["rejected"], rep["wall_hits_with_twin"]) == (1, 1, 0)
    walls = next(x for x in rep["per_instruction"] if x["instruction"] == "Steer clear of the walls.")
    assert (walls["rejected"], walls["wall_hits_with_twin"]) == (1, 0)
    assert rep["driven"][0]["twin_ok"] is False and "would hit the" in rep["driven"][0]["twin_reason"]
    assert rep["driven"][2]["twin_ok"] is True and rep["driven"][3]["twin_ok"] is None  # reversed; unparsed
    assert "with the twin: 1 rejected, wall hits 0 of 4" in r.output


def test_answers_and_a_model_together_are_refused():
    p = _rxr("eval-control", "--answers", "x.json", "--model", "oracle")
    assert p.returncode == 1 and "not both" in p.stderr


def test_eval_control_verify_reports_the_shielded_row_beside_the_models_own(tmp_path):
    """A params file whose centerline answer hits a wall on the oval: the twin rejects it, the model's row keeps it."""
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"centerline": {"qn": 0, "qalpha": 0, "v_min": 5},  # crashes on the oval after 0.65 s
                                  "reverse": {"v_min": -2, "v_max": -1}}))
    js = tmp_path / "r.json"
    r = runner.invoke(app, ["eval-control", "--model", f"params:{params}", "--track", "oval", "--protocol", "train",
                            "--workers", "2", "--verify", "--json", str(js)])
    assert r.exit_code == 0, r.output
    rep = json.loads(js.read_text())
    own, ver = rep["behaviours"], rep["verified"]
    assert own["centerline"]["wall_hits"] == 5 and own["centerline"]["improvement_pct"] < -1000  # the model's own row
    assert ver["behaviours"]["centerline"] == {"error": own["centerline"]["baseline"], "improvement_pct": 0.0,
                                               "rejected": 5, "wall_hits": 0}
    assert ver["behaviours"]["reverse"]["rejected"] == 0  # a good answer passes
    assert ver["behaviours"]["reverse"]["improvement_pct"] == own["reverse"]["improvement_pct"] > 90
    # the defaults answer speed and smooth: they pass; the defaults' speed prompts are not reverse prompts
    assert ver["reasons"] == {"contact": 5} and ver["rejected"] == 5 and ver["checks"] == 3
    assert ver["improvement_pct"] > rep["improvement_pct"] and ver["check_s_median"] > 0
    assert all("would hit the" in p["reason"] for p in ver["prompts"] if not p["ok"])
    assert "With the digital twin" in r.output and "rejected: 5 (contact 5)" in r.output


# ------------------------------------------------------------------ one meaning per flag name


def _options():
    """(command path, flag name, option type name, help) of every visible option of the app."""
    import types as pytypes
    import typing
    from pathlib import Path

    import typer.core

    def kind(t) -> str:
        if isinstance(t, pytypes.UnionType) or typing.get_origin(t) is typing.Union:
            t = next(a for a in typing.get_args(t) if a is not type(None))
        if typing.get_origin(t) in (list, tuple):
            t = typing.get_args(t)[0]
        return {Path: "path", str: "str", int: "int", float: "float", bool: "bool"}.get(t, str(t))

    def walk(c, prefix=()):
        if isinstance(c, typer.core.TyperGroup):
            for n, s in c.commands.items():
                yield from walk(s, prefix + (n,))
        else:
            yield " ".join(prefix), c

    for path, c in walk(typer.main.get_command(app)):
        for p in c.params:
            if isinstance(p, typer.core.TyperOption) and not p.hidden:
                for name in p.opts:
                    yield path, name, kind(p.type_descriptor.annotation), p.help or ""


def test_no_flag_name_has_two_meanings():
    from robotxr1_cli.cli.flags import FLAG_MEANINGS, RENAMED

    # a path may be typed str (the trainers' dataclass fields) or Path: one kind
    opts = [(p, n, "path" if k == "str" and FLAG_MEANINGS.get(n, ("", ""))[1] == "path" else k, h)
            for p, n, k, h in _options()]
    assert len({o[0] for o in opts}) > 20 and any(o[1] == "--out" for o in opts)  # the walk sees every command
    bad = []
    for path, name, kind, help_ in opts:
        if name in FLAG_MEANINGS:
            _, want, word = FLAG_MEANINGS[name]
            if kind != want or word.lower() not in help_.lower():
                bad.append(f"{path} {name}: {kind}, help {help_[:60]!r} (table: {want}, '{word}')")
    assert not bad, "options that do not mean what docs/architecture.md's flag table says:\n" + "\n".join(bad)
    kinds: dict[str, set] = {}
    for path, name, kind, _ in opts:
        kinds.setdefault(name, set()).add(kind)
    assert not {n: k for n, k in kinds.items() if len(k) > 1}, "flag names with two types across commands"
    for path, table in RENAMED.items():  # an old spelling is no visible option of its command any more
        assert not [o for o in opts if o[0] == path and o[1] in table], path


def test_old_spellings_are_rewritten_for_one_release_with_a_line():
    from robotxr1_cli.cli.flags import rewrite

    said = []
    assert rewrite(["quantize", "--model", "m", "--out", "x.gguf"], said.append) == ["quantize", "--model", "m", "--output",
                                                                                     "x.gguf"]
    assert rewrite(["bench", "inference", "--prompts=2"], said.append) == ["bench", "inference", "--limit=2"]
    assert rewrite(["sft", "--out", "runs/sft"], said.append) == ["sft", "--out", "runs/sft"]  # --out is a folder there
    assert rewrite(["eval-control", "--prompts", "B'"], said.append) == ["eval-control", "--prompts", "B'"]
    assert len(said) == 2 and "--out is now --output" in said[0]
    p = _rxr("trend", "--out", "/nonexistent/x.md", "docs/results/tiny-pipeline.json")
    assert "--out is now --output" in p.stderr


@pytest.mark.parametrize("command,cls_name", [("tiny-pipeline", "PipelineConfig"), ("tiny-judge", "JudgeConfig")])
def test_recipe_commands_take_their_options_from_the_config_dataclass(command, cls_name):
    """Each option of tiny-pipeline and tiny-judge is a field of its dataclass, with the field's help; a flag given on
    the command line reaches the config (tuples split, integers checked), one that is left out keeps the default."""
    import typer.main

    from robotxr1_cli.recipes import config
    from robotxr1_cli.train.config import field_help

    cls = getattr(config, cls_name)
    cmd = typer.main.get_command(app).commands[command]
    by_name = {p.name: p for p in cmd.params}
    assert set(cls.CLI_OPTIONS) <= set(by_name) and set(by_name) - set(cls.CLI_OPTIONS) <= {"budget", "resume"}
    for name in cls.CLI_OPTIONS:
        text, flag = field_help(cls, name)
        assert by_name[name].help.startswith(text), name
        assert (flag or "--" + name.replace("_", "-")).split("/")[0] in by_name[name].opts, name
    from robotxr1_cli.cli.recipes_cmd import _config_fields

    got = _config_fields(cls, {"seeds": "3, 4", "out": "x", "publish": None})
    assert got == {"seeds": (3, 4), "out": "x"}
    with pytest.raises(Exception, match="comma-separated integers"):
        _config_fields(cls, {"seeds": "3,x"})
