"""One meaning per flag name: the table of names the CLI uses, and the old spellings kept for one release.

``FLAG_MEANINGS`` says what a flag name means everywhere it appears (with the option type and a word of its help
that go with that meaning); ``tests/test_cli.py`` walks the typer app and checks every visible option against it,
and checks that no name has two types across commands, so a new option cannot give a name a second meaning.
``RENAMED`` maps a command's old spelling to its new one: ``rewrite`` turns the old into the new before typer
parses the line and prints one deprecation line, so a script written for the last release still runs.
"""

from __future__ import annotations

# name -> (meaning, the option's type where it appears, a word its help must contain)
FLAG_MEANINGS: dict[str, tuple[str, str, str]] = {
    "--out": ("a folder (a run folder, a data set folder, a model folder); one file is --output FILE", "path", "folder"),
    "--output": ("one output file (JSONL, GGUF, Markdown, a cache file)", "path", "file"),
    "--json": ("write a JSON report to this file", "path", "json"),
    "--csv": ("write rows as CSV to this file", "path", "csv"),
    "--verify": ("check answers on the digital twin (a copy of the car and its MPC)", "bool", "twin"),
    "--twin-track": ("the track of the digital twin that checks each answer", "str", "twin"),
    "--keep-verified": ("keep only the teacher answers that pass a check (a rollout, or the rule label)", "bool", "keep"),
    "--budget": ("a named training budget of a recipe: hour, long or smoke", "str", "hour"),
    "--max-rollouts": ("rollouts in all (a search budget)", "int", "rollouts"),
    "--windows-file": ("a JSONL file of labelled decision windows", "path", "windows"),
    "--dataset": ("a data file to read (SFT conversations, labelled windows)", "path", ""),
    "--limit": ("use N items (windows or prompts) of the input", "int", ""),
    "--max-new-tokens": ("the token budget of one completion (generation may stop earlier)", "int", "token"),
    "--new-tokens": ("exactly N generated tokens per prompt, end of text suppressed (benchmarks)", "int", "token"),
    "--show-prompt": ("print the prompt sent to the model", "bool", "prompt"),
    "--per-prompt": ("also print one row per prompt", "bool", "row"),
    "--prompts": ("a behaviour set (B, B' or a JSON file of prompts)", "str", "behaviour"),
}

# command path -> {old spelling: new spelling}; accepted for one release, with a line on stderr
RENAMED: dict[str, dict[str, str]] = {
    "oracle": {"--out": "--output", "--budget": "--max-rollouts"},
    "generate-sft-dataset": {"--out": "--output", "--windows": "--windows-file", "--verify": "--keep-verified"},
    "quantize": {"--out": "--output"},
    "trend": {"--out": "--output"},
    "tiny-judge": {"--windows": "--decision-sft-windows"},
    "serve": {"--verify": "--twin-track"},
    "eval-control": {"--show-prompts": "--per-prompt"},
    "bench inference": {"--prompts": "--limit"},
}
GROUPS = ("tracks", "bench")  # commands with subcommands: their path is two words


def rewrite(argv: list[str], warn=None) -> list[str]:
    """``argv`` (without the program name) with a command's old flag spellings replaced by the new ones."""
    words = [a for a in argv if not a.startswith("-")]
    if not words:
        return argv
    path = " ".join(words[:2]) if words[0] in GROUPS and len(words) > 1 else words[0]
    table = RENAMED.get(path)
    if not table:
        return argv
    out = []
    for a in argv:
        name, eq, value = a.partition("=")
        if name in table:
            if warn:
                warn(f"rxr {path}: {name} is now {table[name]}; the old spelling goes in the next release")
            a = table[name] + (eq + value if eq else "")
        out.append(a)
    return out
