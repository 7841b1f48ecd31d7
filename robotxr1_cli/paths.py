"""Where rxr finds its data: the project's data folders, the track search path, and per-user state.

The project's data (``tracks/``, ``datasets/``, ``rag/``) is read from the
source checkout when rxr runs from one (an editable install), and otherwise
from the copy inside the installed package (``robotxr1_cli/_data``). Tracks
are searched along a path (``track_search_path``); memories can be replaced
with ``--rag-dir``; behaviour sets and parameter files are also taken by path.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
_CHECKOUT = PACKAGE_DIR.parent


def project_data(name: str) -> Path:
    """``tracks``, ``datasets`` or ``rag``: the source checkout's folder, else the package's own copy."""
    src = _CHECKOUT / name
    if (_CHECKOUT / "pyproject.toml").is_file() and src.is_dir():
        return src
    return PACKAGE_DIR / "_data" / name


TRACKS_DIR = project_data("tracks")
DATASETS_DIR = project_data("datasets")
RAG_DIR = project_data("rag")
# the shipped decision windows (``make data``): the default of every command that reads windows, from any folder
TRAIN_WINDOWS = DATASETS_DIR / "decision" / "train.jsonl"
TEST_WINDOWS = DATASETS_DIR / "decision" / "test.jsonl"

TRACK_PATH_ENV = "RXR_TRACK_PATH"


def track_search_path(extra: list[str | Path] | None = None) -> list[Path]:
    """Folders searched for tracks, first match wins.

    Order: folders given explicitly, then ``$RXR_TRACK_PATH`` (os.pathsep
    separated), then the project's own ``tracks/`` (the oval and the race
    stack's Circle and Grand Tour). ``env.tracks`` adds the user's imported
    tracks after the explicit ones.
    """
    out: list[Path] = [Path(p) for p in (extra or [])]
    env = os.environ.get(TRACK_PATH_ENV, "")
    out += [Path(p) for p in env.split(os.pathsep) if p]
    out.append(TRACKS_DIR)
    seen: list[Path] = []
    for p in out:
        if p not in seen:
            seen.append(p)
    return seen


def rxr_home() -> Path:
    """Per-user state (imported tracks, caches, oracle results): ``$RXR_HOME`` or ``~/.rxr``."""
    return Path(os.environ.get("RXR_HOME", Path.home() / ".rxr"))
