"""``--resume`` for the recipes: keep the training stages an interrupted run finished, and train the rest.

A recipe run first writes ``rxr_recipe.json`` into its folder: the recipe, the commit, a hash of rxr's source
and every setting. With ``--resume`` the folder must hold the same recipe, source and settings, so that every
stage the run would train is the stage the earlier run trained. Each training stage writes ``rxr_stage.json``
(what it was asked to train, and a fingerprint of the model it starts from) into its own folder before it
starts, and the trainer writes ``rxr_train.json`` when it has saved the model. A stage is kept when both are
there and agree with what this run asks, and the model it starts from is the one it started from: whatever
starts from a stage that trains again trains again. A stage that was cut off goes on from its last complete
checkpoint, when it has one and what it starts from was kept; otherwise its folder is cleared and it trains
from the start. GGUF files and every evaluation are made again; they take minutes, and they are the numbers
the report prints.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from robotxr1_cli.errors import BadConfig
from robotxr1_cli.files import write_json
from robotxr1_cli.train.runtime import checkpoint_folders, step_of

STATE = "rxr_recipe.json"
STAGE = "rxr_stage.json"
DONE = "rxr_train.json"


def source_hash() -> str:
    """A hash of rxr's own source (every ``.py`` file of the package): equal only for the same code, committed or
    not, with git or without."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def fingerprint(model: str | Path) -> list:
    """What a stage starts from, as it is on disk: the name, size and modification time of a model folder's config
    and weights (a model that trains again in place changes them). A hub name or missing path gives []."""
    folder = Path(model)
    if not folder.is_dir():
        return []
    return [[f.name, f.stat().st_size, f.stat().st_mtime_ns] for f in sorted(folder.iterdir())
            if f.is_file() and (f.name == "config.json" or f.suffix in (".safetensors", ".bin"))]


def _read(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _plain(value):
    """``value`` as it reads back from JSON (tuples become lists), so that settings compare equal."""
    return json.loads(json.dumps(value, default=str))


class Resume:
    """What a recipe run keeps from an earlier, interrupted run in the same folder (nothing without ``--resume``)."""

    def __init__(self, out: Path, recipe: str, settings: dict, commit: str, enabled: bool) -> None:
        self.out, self.enabled = Path(out), enabled
        self.kept: list[str] = []  # the stages kept, by label
        self.continued: list[str] = []  # the stages that went on from a checkpoint
        self._trained: list[Path] = []  # the folders that trained (or were built) in this run
        settings = _plain(settings)
        source = source_hash()
        path = self.out / STATE
        if enabled:
            old = _read(path)
            if not isinstance(old, dict):
                raise BadConfig(f"--resume: {self.out} holds no {recipe} run to go on with (no {STATE}); "
                                "start without --resume")
            if old.get("recipe") != recipe:
                raise BadConfig(f"--resume: {self.out} holds an rxr {old.get('recipe')} run, not {recipe}; "
                                "choose its run folder, or start without --resume")
            before = old.get("settings", {})
            diff = sorted(k for k in set(before) | set(settings) if before.get(k) != settings.get(k))
            if diff:
                raise BadConfig(f"--resume: {self.out} was started with other settings ({', '.join(diff)}); give the "
                                "flags it was started with, or start without --resume in another --out")
            if old.get("source") != source:
                raise BadConfig(f"--resume: {self.out} was started by other code (commit {old.get('commit')}, this is "
                                f"{commit}); what other code trained is not kept: start without --resume in another "
                                "--out")
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(path, {"recipe": recipe, "commit": commit, "source": source, "settings": settings})

    def _derived(self, model: str | Path) -> bool:
        """Whether ``model`` is, or lies in, a folder that trained in this run."""
        m = Path(model).resolve()
        return any(m == t or t in m.parents for t in self._trained)

    def built(self, label: str, folder: Path, marker: str) -> bool:
        """Whether a model this run builds (not trains) in ``folder`` can be kept: with ``--resume``, when its
        ``marker`` file is there (the folder is written whole or not at all). When not, the caller builds it."""
        if self.enabled and (folder / marker).is_file():
            self.kept.append(label)
            return True
        self._trained.append(folder.resolve())
        return False

    def stage(self, label: str, fields: dict) -> dict | None:
        """None when the training stage ``label`` (a trainer's settings, ``fields``, with its ``model`` and ``out``)
        is kept; otherwise the settings to train it with (``resume: True`` when it goes on from a checkpoint),
        its folder made ready and its request written."""
        out = Path(fields["out"])
        asked = {"fields": _plain(fields), "from": fingerprint(fields["model"])}
        fresh = self.enabled and not self._derived(fields["model"]) and _read(out / STAGE) == asked
        done = _read(out / DONE)
        if fresh and isinstance(done, dict) and all(done.get("config", {}).get(k) == v for k, v in asked["fields"].items()):
            self.kept.append(label)
            return None
        go_on = False
        if fresh:
            complete, _ = checkpoint_folders(out / "checkpoints") if (out / "checkpoints").is_dir() else ([], [])
            go_on = bool(complete) and step_of(str(complete[-1])) < int(fields.get("max_steps", 0))
        (out / DONE).unlink(missing_ok=True)  # what trains now is not done, whatever an earlier run left here
        if self.enabled and not go_on and out.exists():
            (out / STAGE).unlink(missing_ok=True)  # first, so that a kill inside rmtree keeps nothing of it
            shutil.rmtree(out)  # an earlier run's stage that this run trains again, from the start
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / STAGE, asked)
        self._trained.append(out.resolve())
        if go_on:
            self.continued.append(label)
            return {**fields, "resume": True}
        return fields

    def summary(self) -> dict:
        """What results.json records: whether the run went on with an earlier one, and what it kept."""
        return {"resumed": self.enabled, "kept": list(self.kept), "continued": list(self.continued)}
