"""Atomic file writes: a reader never sees half a file, a failure leaves the old one."""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import yaml

from robotxr1_cli.errors import BadConfig, BadData


@contextmanager
def atomic_path(path: str | Path, suffix: str = ""):
    """Yields a temporary path next to ``path``; renamed onto it on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # what a plain open() would give, not mkstemp's 0600
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path, obj) -> None:
    """Write ``obj`` to ``path`` as indented JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2) + "\n")


def write_csv(path, rows: list[dict]) -> None:
    """Write dict rows to ``path`` as CSV, atomically; columns: all keys, first seen first; dicts and lists as JSON."""
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in r.items()})


def write_jsonl(path, rows) -> int:
    """Write ``rows`` to ``path`` as JSON lines, atomically; returns how many were written."""
    n = 0
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
            n += 1
    return n


def read_config_file(path, what: str, fmt: str | None = None):
    """A JSON or YAML file's contents, or one line naming ``what`` and the fault.

    ``fmt`` is ``json`` or ``yaml``; by default the suffix decides (``.json`` is JSON, anything else YAML).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise BadConfig(f"{what} {path} not found") from None
    except IsADirectoryError:
        raise BadConfig(f"{what} {path} is a folder; pass the file") from None
    if (fmt or ("json" if path.suffix == ".json" else "yaml")) == "json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as e:
            raise BadConfig(f"{what} {path} is not valid JSON: {e.msg} (line {e.lineno})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise BadConfig(f"{what} {path} is not valid YAML: {e}") from None


def read_jsonl(path) -> list[dict]:
    """The objects of a JSON-lines file, blank lines skipped; BadData if it is missing or a line is not JSON."""
    path = Path(path)
    if not path.is_file():
        raise BadData(f"{path} not found")
    out = []
    with open(path) as f:
        for i, line in enumerate(f, 1):
            if line.strip():
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError as e:
                    raise BadData(f"{path}:{i} is not valid JSON ({e.msg})") from None
    return out


@contextmanager
def atomic_dir(path: str | Path):
    """Yields a temporary folder next to ``path``; it replaces ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        if path.exists():
            old = path.with_name(f".{path.name}.old.{os.getpid()}")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
