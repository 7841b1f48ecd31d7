"""What the recipes (``tiny-pipeline``, ``tiny-judge``) share: timing a stage, the code's provenance and the
settings a resume compares, choosing the best on validation, running training jobs side by side, and writing a
run's results, report and published pair."""

from __future__ import annotations

import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

from robotxr1_cli.files import atomic_path, write_json
from robotxr1_cli.recipes.resume import Resume

NO_CHECKPOINT = 10_000  # save_steps past every stage's step count: a stage writes its model at the end only


@contextmanager
def timed(times: dict, name: str):
    """Time a stage of the run into ``times[name]`` (wall seconds)."""
    t = time.perf_counter()
    try:
        yield
    finally:
        times[name] = round(time.perf_counter() - t, 1)


def run_parallel(jobs: list[tuple[str, str, dict]], parallel: int, threads: int, times: dict, say,
                 after: dict[str, str] | None = None, resume: Resume | None = None) -> None:
    """Run ``(label, command, config)`` training jobs as ``rxr COMMAND --config FILE`` processes, ``parallel`` at a
    time with ``threads`` CPU threads each, in order except that a job named in ``after`` (label -> label) waits
    for that job to finish; each job's log is ``log.txt`` in its out folder and its wall time goes to
    ``times[label]``. With ``resume``, a job it keeps counts as finished at once. A failed job raises RxrError with
    the end of its log once the running ones have finished; on any other exit (an error here, Ctrl-C) the running
    trainers are stopped."""
    from robotxr1_cli.errors import RxrError

    after = after or {}
    labels = {label for label, _, _ in jobs}
    if any(a not in labels or b not in labels for a, b in after.items()):
        raise ValueError(f"run_parallel: 'after' names a job that is not in the list: {after}")
    q = _JobQueue(list(jobs), after, threads, times, say, resume)
    try:
        while q.waiting or q.running:
            while len(q.running) < parallel and not q.failed and q.start_next():
                pass
            if not q.running:
                if q.failed or not q.waiting:
                    break
                raise ValueError(f"run_parallel: jobs that wait on each other: {[j[0] for j in q.waiting]}")
            time.sleep(0.5)
            q.reap()
    finally:
        q.stop()  # only on an exception: the loop ends with none running
    if q.failed:
        raise RxrError("tiny-pipeline: " + "\n".join(q.failed))


class _JobQueue:
    """run_parallel's state: jobs waiting, trainer processes running, labels finished, failures with their log."""

    def __init__(self, waiting: list, after: dict[str, str], threads: int, times: dict, say, resume: Resume | None):
        import os

        self.waiting, self.after, self.times, self.say, self.resume = waiting, after, times, say, resume
        self.env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
        self.running: list[tuple[str, subprocess.Popen, Path, float]] = []
        self.finished: set[str] = set()
        self.failed: list[str] = []

    def start_next(self) -> bool:
        """Start the first job whose predecessor has finished (or count a kept one as finished); False if none."""
        import sys

        import yaml

        ready = [j for j in self.waiting if self.after.get(j[0]) in (None, *self.finished)]
        if not ready:
            return False
        self.waiting.remove(ready[0])
        label, command, asked = ready[0]
        fields = self.resume.stage(label, asked) if self.resume else asked
        if fields is None:
            self.say(f"{command}: {label} (kept: it finished in the run this one goes on with)")
            self.finished.add(label)
            return True
        out = Path(fields["out"])
        out.mkdir(parents=True, exist_ok=True)
        conf = out / "pipeline_config.yaml"
        conf.write_text(yaml.safe_dump(fields, sort_keys=True))
        log = out / "log.txt"
        self.say(f"{command}: {label}")
        with open(log, "w") as fh:
            proc = subprocess.Popen([sys.executable, "-m", "robotxr1_cli", command, "--config", str(conf)],
                                    stdout=fh, stderr=subprocess.STDOUT, env=self.env)
        self.running.append((label, proc, log, time.perf_counter()))
        return True

    def reap(self) -> None:
        """Record the jobs that ended: their wall time, and a failure with the end of its log."""
        for item in list(self.running):
            label, proc, log, t0 = item
            if proc.poll() is None:
                continue
            self.running.remove(item)
            self.finished.add(label)
            self.times[label] = round(time.perf_counter() - t0, 1)
            if proc.returncode != 0:
                tail = "\n".join(log.read_text(errors="replace").splitlines()[-15:])
                self.failed.append(f"{label} failed (exit {proc.returncode}; {log}):\n{tail}")

    def stop(self) -> None:
        for _, proc, _, _ in self.running:
            proc.terminate()
        for _, proc, _, _ in self.running:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def settings(cfg) -> dict:
    """A recipe config's settings, for ``--resume`` to compare: every field but where the run goes and how it was
    typed."""
    return {k: v for k, v in cfg.__dict__.items() if k not in ("out", "publish", "command")}


def git_commit() -> str:
    """The checkout's commit (``-dirty`` with uncommitted changes to tracked files), or ``unknown``."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if dirty else "")


def best_seed(rows: list[dict], key: str) -> dict:
    """The row with the best ``key`` on validation; a tie goes to the lower seed."""
    return max(rows, key=lambda d: (d[key], -d["seed"]))


def write_run(out: Path, results: dict, text: str, publish: str | None, name: str, published: dict) -> Path:
    """A recipe's results.json and report.md in ``out`` and, with ``publish``, NAME.md and NAME.json (the published
    numbers) there, each written atomically; returns the report's path."""
    write_json(out / "results.json", results)
    report = out / "report.md"
    with atomic_path(report) as tmp:
        tmp.write_text(text)
    if publish:
        pub = Path(publish)
        pub.mkdir(parents=True, exist_ok=True)
        with atomic_path(pub / f"{name}.md") as tmp:
            tmp.write_text(text)
        write_json(pub / f"{name}.json", published)
    return report
