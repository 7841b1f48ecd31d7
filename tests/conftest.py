import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # tests never reach a hub; loaders must say so clearly
# the compiled MPC and plant (env/codegen.py): one cache for every test and every fresh $RXR_HOME of a run, in the
# checkout (a fresh clone builds it from nothing, once)
os.environ.setdefault("RXR_CODEGEN_DIR", os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                                      ".cache", "codegen"))
if os.environ.get("PYTEST_XDIST_WORKER"):
    # two workers on two cores: one thread each, or torch's and llama.cpp's spinning pools thrash each other
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("RXR_THREADS", "1")

import pytest

# tests that build or load a real model (torch, llama.cpp) or run the oracle search are slow:
# `make test-quick` leaves them out, `make test` (and CI) runs them
SLOW_FIXTURES = {"tiny_dir", "tiny_f16", "tiny_q5", "hf", "gguf16", "oracle_file", "retriever_mpc"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if SLOW_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def grand_tour():
    from robotxr1_cli.env.tracks import load_track

    return load_track("grand_tour")


@pytest.fixture(scope="session")
def circle():
    from robotxr1_cli.env.tracks import load_track

    return load_track("circle")


@pytest.fixture(scope="session")
def oval():
    from robotxr1_cli.env.tracks import load_track

    return load_track("oval")


@pytest.fixture(scope="session")
def gt_roller(grand_tour):
    from robotxr1_cli.env.rollout import Roller, RolloutConfig

    return Roller(RolloutConfig(track="grand_tour"), track=grand_tour)


def _session_root(tmp_path_factory):
    """This test session's temp root, shared by its xdist workers (and only by them)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def _shared_build(tmp_path_factory, name: str, build):
    """Build an artefact once for all xdist workers (a file lock in the shared base temp)."""
    from filelock import FileLock

    root = _session_root(tmp_path_factory)
    out = root / name
    with FileLock(str(root / f"{name}.lock")):
        if not (out.exists() and (out / "done").exists() if out.suffix == "" else out.exists()):
            build(out)
            if out.suffix == "":
                (out / "done").write_text("1")
    return out


@pytest.fixture(scope="session")
def rxr_home(tmp_path_factory):
    """A private $RXR_HOME shared by the workers (RAG cache, imported tracks)."""
    import os

    home = _session_root(tmp_path_factory) / "rxr_home"
    home.mkdir(exist_ok=True)
    os.environ["RXR_HOME"] = str(home)
    return home


@pytest.fixture(scope="session")
def tiny_dir(tmp_path_factory, rxr_home):
    from robotxr1_cli.llm.tiny import build_tiny

    return _shared_build(tmp_path_factory, "tiny", lambda out: build_tiny(out, force=True))


@pytest.fixture(scope="session")
def tiny_f16(tmp_path_factory, tiny_dir):
    from robotxr1_cli.deploy.quantize import run_quantize

    return _shared_build(tmp_path_factory, "tiny-f16.gguf", lambda out: run_quantize(str(tiny_dir), out, "f16", check=False))


@pytest.fixture(scope="session")
def tiny_q5(tmp_path_factory, tiny_dir):
    from robotxr1_cli.deploy.quantize import run_quantize

    return _shared_build(tmp_path_factory, "tiny-q5.gguf", lambda out: run_quantize(str(tiny_dir), out, "q5_k_m", check=False))


@pytest.fixture(scope="session")
def retriever_mpc(rxr_home):
    from robotxr1_cli.llm.rag import load_retriever

    return load_retriever("mpc")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False
    except OSError:
        return True


def _kill_owner_and_check_workers(script: str) -> None:
    """Run ``script`` (it prints its pool's two worker pids), kill -9 it, and expect the workers gone within 10 s."""
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    pids = [int(x) for x in p.stdout.readline().split()]
    assert len(pids) == 2 and all(_alive(x) for x in pids)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(x) for x in pids):
        time.sleep(0.2)
    assert not any(_alive(x) for x in pids), "workers outlived their killed owner"


@pytest.fixture
def kill_owner_and_check_workers():
    """The check that a pool's workers die with their owner (rollout pools, parallel judges); Linux (/proc)."""
    return _kill_owner_and_check_workers
