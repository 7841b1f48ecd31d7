"""CasADi functions compiled to C once and cached: the MPC's QP data and the plant, out of CasADi's virtual machine.

``compiled(f)`` generates C for an SX function (``Function.generate``), compiles it with the system C compiler
into a shared library under ``$RXR_HOME/codegen`` (or ``$RXR_CODEGEN_DIR``) and returns it loaded with ``casadi.external``. The library's
name holds a hash of the serialized function, the compiler's version, the flags and CasADi's version, so each
configuration (horizon, vehicle, control rate) builds once and is reused by every later process. Two processes
that build the same library at once wait for each other on a lock file; a build is written to a temporary name
and renamed, so no process loads a half-written library.

The generated code evaluates the same operations in the same order, without fast-math, so its outputs are
equal to the virtual machine's (a test compares them). Without a C compiler, with ``RXR_CODEGEN=0``, or when a
build fails, ``compiled`` returns ``f`` unchanged and ``path_used`` says so.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import casadi as ca

from robotxr1_cli.paths import rxr_home

CFLAGS = ("-O1", "-fPIC", "-shared")  # -O2 compiles the QP data four times slower for no measurable gain
ENV = "RXR_CODEGEN"
_used: dict[str, str] = {}  # function name -> "codegen" or "vm (why)", for `rxr bench sim`
_why: dict[int, str] = {}  # id of a function compiled() returned -> its path (a cached one is marked again)


def enabled() -> bool:
    return os.environ.get(ENV, "1") != "0"


@lru_cache(maxsize=1)
def compiler() -> tuple[str, str] | None:
    """(path, first line of its --version) of the C compiler ($CC, else cc, else gcc), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        path = shutil.which(name) if name else None
        if path:
            try:
                ver = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30).stdout
            except (OSError, subprocess.SubprocessError):
                continue
            return path, (ver.splitlines() or [""])[0]
    return None


def library_path(f: ca.Function, cc_version: str) -> Path:
    """Where the compiled ``f`` lives: its name and a hash of what it is and what builds it."""
    h = hashlib.sha256()
    for part in (f.serialize(), cc_version, " ".join(CFLAGS), ca.CasadiMeta.version()):
        h.update(part.encode())
    return cache_dir() / f"{f.name()}-{h.hexdigest()[:20]}.so"


def cache_dir() -> Path:
    """``$RXR_CODEGEN_DIR``, else ``$RXR_HOME/codegen``."""
    return Path(os.environ.get("RXR_CODEGEN_DIR") or rxr_home() / "codegen")


def _build(f: ca.Function, cc: str, so: Path) -> None:
    import fcntl

    so.parent.mkdir(parents=True, exist_ok=True)
    with open(so.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another process building it: wait, then find it built
        if so.is_file():
            return
        with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
            gen = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
            gen.add(f)
            src = gen.generate(tmp + os.sep)  # into this build's own folder, never the working folder
            out = Path(tmp) / so.name
            subprocess.run([cc, *CFLAGS, src, "-o", str(out), "-lm"], check=True, capture_output=True, text=True,
                           timeout=900)
            os.replace(out, so)


@lru_cache(maxsize=32)
def _load(name: str, so: str) -> ca.Function:
    return ca.external(name, so)


def compiled(f: ca.Function) -> ca.Function:
    """``f`` compiled to C and loaded (built once per configuration), or ``f`` itself when that cannot be done."""
    g = _compiled(f)
    _why[id(g)] = _used[f.name()]
    return g


def mark(g: ca.Function) -> ca.Function:
    """Record again the path of a function ``compiled`` returned earlier (one a cache hands out); returns it."""
    if id(g) in _why:
        _used[g.name()] = _why[id(g)]
    return g


def _compiled(f: ca.Function) -> ca.Function:
    if not enabled():
        _used[f.name()] = f"vm ({ENV}=0)"
        return f
    cc = compiler()
    if cc is None:
        _used[f.name()] = "vm (no C compiler)"
        return f
    so = library_path(f, cc[1])
    try:
        if not so.is_file():
            _build(f, cc[0], so)
        g = _load(f.name(), str(so))
    except (OSError, RuntimeError, subprocess.SubprocessError) as e:
        _used[f.name()] = f"vm (build failed: {str(e).splitlines()[0][:80] if str(e) else type(e).__name__})"
        return f
    _used[f.name()] = "codegen"
    return g


@contextmanager
def switched_off():
    """Build on CasADi's virtual machine inside the block (``RXR_CODEGEN=0`` for this process), as before it after."""
    before = os.environ.get(ENV)
    os.environ[ENV] = "0"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = before


def path_used() -> dict[str, str]:
    """Which path each function this process asked for runs on."""
    return dict(_used)
