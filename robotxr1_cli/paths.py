"""Where rxr finds its data: the repository's data folders and the track search path."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
TRACKS_DIR = REPO_ROOT / "tracks"
DATASETS_DIR = REPO_ROOT / "datasets"
RAG_DIR = REPO_ROOT / "rag"

TRACK_PATH_ENV = "RXR_TRACK_PATH"


def track_search_path(extra: list[str | Path] | None = None) -> list[Path]:
    """Folders searched for tracks, first match wins.

    Order: folders given explicitly, then ``$RXR_TRACK_PATH`` (os.pathsep
    separated), then the project's own ``tracks/``, then the race stack's
    tracks in ``../shared/data/tracks`` next to the repository when present.
    """
    out: list[Path] = [Path(p) for p in (extra or [])]
    env = os.environ.get(TRACK_PATH_ENV, "")
    out += [Path(p) for p in env.split(os.pathsep) if p]
    out.append(TRACKS_DIR)
    out.append(REPO_ROOT.parent / "shared" / "data" / "tracks")
    seen: list[Path] = []
    for p in out:
        if p not in seen:
            seen.append(p)
    return seen


def rxr_home() -> Path:
    """Per-user state (imported tracks, caches): ``$RXR_HOME`` or ``~/.rxr``."""
    return Path(os.environ.get("RXR_HOME", Path.home() / ".rxr"))
