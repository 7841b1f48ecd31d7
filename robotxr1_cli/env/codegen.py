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
_so: dict[int, tuple[ca.Function, str]] = {}  # id of a loaded compiled function -> it and its library (``entry``)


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
    def generate(tmp: str) -> list[str]:
        gen = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
        gen.add(f)
        return [gen.generate(tmp + os.sep), "-lm"]  # into this build's own folder, never the working folder

    _build_locked(cc, so, generate, CFLAGS)


def _build_locked(cc: str, so: Path, generate, flags: tuple[str, ...]) -> None:
    """Build ``so`` once: under a lock (another process building it: wait, then find it built), from the sources
    and link flags ``generate(tmp)`` returns, into a temporary folder, then renamed into place."""
    import fcntl

    so.parent.mkdir(parents=True, exist_ok=True)
    with open(so.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if so.is_file():
            return
        with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
            args = generate(tmp)
            out = Path(tmp) / so.name
            subprocess.run([cc, *flags, *args[:1], "-o", str(out), *args[1:]], check=True, capture_output=True,
                           text=True, timeout=900)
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
        _so[id(g)] = (g, str(so))  # held here, so its id is never another function's
    except (OSError, RuntimeError, subprocess.SubprocessError) as e:
        _used[f.name()] = f"vm (build failed: {str(e).splitlines()[0][:80] if str(e) else type(e).__name__})"
        return f
    _used[f.name()] = "codegen"
    return g


def bind(fb: ca.FunctionBuffer, ins: list, outs: list) -> None:
    """Bind numpy arrays as a FunctionBuffer's inputs and outputs (they must outlive it, and stay in place)."""
    for i, a in enumerate(ins):
        fb.set_arg(i, memoryview(a))  # type: ignore[call-arg]  # the stub names a size the binding refuses
    for i, a in enumerate(outs):
        fb.set_res(i, memoryview(a))  # type: ignore[call-arg]


def entry(g: ca.Function) -> tuple[int, list[int]] | None:
    """The address of a compiled function's generated C entry point (``int name(const double** arg, double** res,
    long long* iw, double* w, int mem)``) and its work sizes (arg, res, iw, w), for C of ours that calls it; None
    for a function on CasADi's virtual machine, or a library whose integer or real type is not 64 bits."""
    import ctypes

    got = _so.get(id(g))
    if got is None or got[0] is not g:
        return None
    so = got[1]
    try:
        lib = ctypes.CDLL(so)
        name = g.name()
        fn, work = getattr(lib, name), getattr(lib, f"{name}_work")
        int_size, real_size = getattr(lib, f"{name}_casadi_int_size"), getattr(lib, f"{name}_casadi_real_size")
    except (OSError, AttributeError):
        return None
    int_size.restype = real_size.restype = ctypes.c_int
    if int_size() != 8 or real_size() != 8:
        return None
    sz = [ctypes.c_longlong(0) for _ in range(4)]
    work.argtypes = [ctypes.POINTER(ctypes.c_longlong)] * 4
    work.restype = ctypes.c_int
    if work(*(ctypes.byref(x) for x in sz)) != 0:
        return None
    return ctypes.cast(fn, ctypes.c_void_p).value or 0, [int(x.value) for x in sz]


class Buffered:
    """``f`` called on numpy arrays through ``Function.buffer``: the inputs are copied into bound buffers, one C
    call evaluates it, the outputs come back as fresh arrays of their shapes. It skips the conversion to and from
    CasADi's DM on every call, and returns the very numbers ``f`` returns. Every input and output must be dense."""

    def __init__(self, f: ca.Function):
        import numpy as np

        if not all(f.sparsity_in(i).is_dense() for i in range(f.n_in())) or not all(
                f.sparsity_out(i).is_dense() for i in range(f.n_out())):
            raise ValueError(f"{f.name()}: Buffered needs dense inputs and outputs")
        self.f = f
        self._fb, self._eval = f.buffer()
        self._in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._shape = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
        bind(self._fb, self._in, self._out)

    def __call__(self, *args):
        import numpy as np

        for buf, a in zip(self._in, args, strict=True):
            buf[:] = np.ravel(np.asarray(a, dtype=float), order="F")
        self._eval()
        return tuple(o.reshape(sh, order="F").copy() for o, sh in zip(self._out, self._shape, strict=True))


def c_library(name: str, source: Path, include: Path | None = None, libdir: Path | None = None,
              libs: tuple[str, ...] = (),
              cflags: tuple[str, ...] = ("-O2", "-ffp-contract=off", "-fPIC", "-shared"),
              depends: tuple[Path, ...] = ()) -> tuple[Path | None, str]:
    """A C file of ours compiled into a shared library (against ``libs`` in ``libdir``, found there at run time
    too), cached like the generated functions by a hash of the source, the compiler, the flags and CasADi's
    version (and of ``depends``, the files it includes). No contraction into fused multiply-adds: the C gives the
    same numbers as the Python it replaces.
    Returns (path, "codegen"), or (None, why) without a compiler, with ``RXR_CODEGEN=0`` or when the build
    fails."""
    if not enabled():
        return None, f"vm ({ENV}=0)"
    cc = compiler()
    if cc is None:
        return None, "vm (no C compiler)"
    flags = (*cflags, *((f"-I{include}",) if include else ()))
    h = hashlib.sha256()
    for part in (source.read_text(), *(d.read_text() for d in depends), cc[1], " ".join(flags), str(libdir),
                 " ".join(libs), ca.CasadiMeta.version()):
        h.update(part.encode())
    so = cache_dir() / f"{name}-{h.hexdigest()[:20]}.so"
    link = ((f"-L{libdir}", *(f"-l{lib}" for lib in libs), f"-Wl,-rpath,{libdir}") if libdir else ()) + ("-lm",)
    try:
        if not so.is_file():
            _build_locked(cc[0], so, lambda tmp: [str(source), *link], flags)
    except (OSError, subprocess.SubprocessError) as e:
        return None, f"vm (build failed: {str(e).splitlines()[0][:80] if str(e) else type(e).__name__})"
    return so, "codegen"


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
