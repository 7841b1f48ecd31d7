"""Simulator + MPC speed: solve times, real-time factor, rollouts per second."""

from __future__ import annotations

import time

import numpy as np

from robotxr1_cli.env import codegen
from robotxr1_cli.env.pool import default_workers, rollout_many
from robotxr1_cli.env.rollout import Roller, RolloutConfig, drive
from robotxr1_cli.env.twin import DigitalTwin
from robotxr1_cli.params import SCHEMA


def random_params(rng: np.random.Generator) -> dict[str, float]:
    """A parameter set drawn uniformly over every parameter's full range."""
    return {p.name: float(rng.uniform(p.low, p.high)) for p in SCHEMA}


def bench_sim(track: str = "grand_tour", workers: int | None = None, pool_rollouts: int | None = None, seed: int = 0,
              compare: bool = True) -> dict:
    """MPC solve times (ms) and failures, one default rollout's real-time factor, and pool rollouts per second.

    With ``compare`` (and the compiled path running), the same rollout and twin check on CasADi's virtual machine
    too (``vm_*``) and their ratios: the real-time factor's (compiled over VM) and the twin check's (compiled / VM).

    Solve times and failures include six stress parameter sets (three behaviour-like, three random from ``seed``).
    """
    workers = workers or default_workers()
    cfg = RolloutConfig(track=track)
    roller = Roller(cfg)
    roller.run({})  # warm caches
    res = roller.run({})
    solve_ms = np.array(roller.mpc.stats.solve_ms)
    sim_s = cfg.settle_s + cfg.record_samples / 50.0
    # stress: behaviour-like and random parameter sets, for failures and the tail
    rng = np.random.default_rng(seed)
    stress: list[dict[str, float]] = [{"v_min": -2.0, "v_max": -1.0}, {"qn": 0.0, "track_safety_margin": 0.9},
                                      {"v_min": 2.0, "v_max": 2.2}]
    stress += [random_params(rng) for _ in range(3)]
    failures = res.solver_failures
    ms = list(solve_ms)
    for p in stress:
        r = roller.run(p)
        failures += r.solver_failures
        ms += roller.mpc.stats.solve_ms
    all_ms = np.array(ms)
    n_pool = pool_rollouts or 4 * workers
    t0 = time.perf_counter()
    rollout_many(cfg, [({}, None)] * n_pool, workers)
    pool_wall = time.perf_counter() - t0
    paths = codegen.path_used()
    vm = bench_vm_path(cfg, roller) if compare and paths.get("qp_data") == "codegen" else None
    side = {}
    wall = res.wall_s
    twin = bench_twin(roller) if vm is None else vm.pop("fast_twin")
    if vm is not None:  # today's path (CasADi's virtual machine) beside the compiled one, in the same run
        wall = vm.pop("fast_rollout_wall_s")
        side = {"vm_" + k: v for k, v in vm.items()} | {
            "realtime_factor_ratio": round(vm["rollout_wall_s"] / wall, 2),
            "twin_check_per_lap_ratio": round(twin["twin_check_s_per_lap"] / vm["twin_check_s_per_lap"], 2)}
    return {
        "track": track,
        "qp_data_path": paths.get("qp_data", "-"), "plant_path": paths.get("plant", "-"),
        "qp_solver_path": qp_solver_path(roller),
        "loop_path": loop_path(roller),
        "mpc_solve_ms_median": round(float(np.median(all_ms)), 3),
        "mpc_solve_ms_p95": round(float(np.percentile(all_ms, 95)), 3),
        "mpc_solve_ms_max": round(float(np.max(all_ms)), 3),
        "mpc_solves": int(len(all_ms)),
        "solver_failures": int(failures),
        "rollout_sim_s": sim_s,
        "rollout_wall_s": round(wall, 3),
        "realtime_factor": round(sim_s / wall, 1),
        "rollouts_per_s": round(n_pool / pool_wall, 2),
        "pool_rollouts": n_pool,
        "workers": workers,
        "upstream_rollout_wall_s": 25.0,
        "speedup_vs_upstream": round(25.0 / wall, 1),
        **twin,
        **side,
    }


def qp_solver_path(roller: Roller) -> str:
    """How this roller's MPC reaches HPIPM: directly (env/qp_direct.py) or through CasADi's conic, and why."""
    from robotxr1_cli.env.qp_direct import why_not

    return "hpipm direct" if roller.mpc.direct is not None else f"hpipm conic ({why_not.get('hpipm', 'not built')})"


def loop_path(roller: Roller) -> str:
    """Where this roller's control periods run: in C (env/closed_loop.py) or in Python, and why."""
    from robotxr1_cli.env.closed_loop import ClosedLoop, why_not

    if ClosedLoop.of(roller.sim, roller.mpc) is not None:
        return "c"
    return why_not.get("loop", "python")


def bench_vm_path(cfg: RolloutConfig, fast: Roller | None = None, repeats: int = 3) -> dict:
    """One default rollout and the twin's check with the QP data and the plant on CasADi's virtual machine and the
    QP through CasADi's conic interface (the path before the compiled one).

    With ``fast`` (a roller on the compiled path), the two paths take turns, ``repeats`` of each: a rollout on
    each, then the twin's checks on each. Each path's rollout wall time is the median of its turns
    (``fast_rollout_wall_s`` for the compiled one), its twin figures those of its median turn per lap
    (``fast_twin``), so a machine that slows down for a while slows both alike."""
    with codegen.switched_off():
        roller = Roller(cfg)
        roller.run({})
    walls: list[float] = []
    fast_walls: list[float] = []
    twins: list[dict] = []
    fast_twins: list[dict] = []
    ms = np.zeros(1)
    for _ in range(repeats if fast is not None else 1):
        if fast is not None:
            fast_walls.append(fast.run({}).wall_s)
        with codegen.switched_off():
            res = roller.run({})
            ms = np.array(roller.mpc.stats.solve_ms)
        walls.append(res.wall_s)
        if fast is not None:
            fast_twins.append(bench_twin(fast))
        with codegen.switched_off():
            twins.append(bench_twin(roller))
    twin = _median_turn(twins)
    sim_s = cfg.settle_s + cfg.record_samples / 50.0
    wall = float(np.median(walls))
    out = {"mpc_solve_ms_median": round(float(np.median(ms)), 3), "mpc_solve_ms_p95": round(float(np.percentile(ms, 95)), 3),
           "rollout_wall_s": round(wall, 3), "realtime_factor": round(sim_s / wall, 1),
           "twin_check_s_per_lap": twin["twin_check_s_per_lap"]}
    if fast is not None:
        out["fast_rollout_wall_s"] = float(np.median(fast_walls))
        out["fast_twin"] = _median_turn(fast_twins)
    return out


def _median_turn(twins: list[dict]) -> dict:
    """Of several ``bench_twin`` turns, the one with the median check time per lap."""
    return sorted(twins, key=lambda t: t["twin_check_s_per_lap"])[len(twins) // 2]


def bench_twin(roller: Roller, repeats: int = 3) -> dict:
    """deploy-chat's --verify latency on one core: answer to verdict for a driving car (to the end of the next
    lap, at most 30 s ahead), the same per lap of the track, and for an answer rejected at a wall."""
    roller.start()
    drive(roller.sim, roller.mpc, 100)  # the car has been driving 5 s
    twin = DigitalTwin(roller.track)
    checks = [twin.check_from(roller.sim, roller.mpc, {}) for _ in range(repeats)]
    wall = twin.check_from(roller.sim, roller.mpc, {"qn": 0.0, "qalpha": 0.0, "v_min": 5.0})  # rejected: a wall
    check_s = float(np.median([v.check_s for v in checks]))
    return {"twin_check_sim_s": round(checks[0].driven_s, 2), "twin_check_m": round(checks[0].driven_m, 1),
            "twin_check_s": round(check_s, 3),
            "twin_check_s_per_lap": round(check_s * roller.track.length / max(checks[0].driven_m, 1e-6), 3),
            "twin_reject_check_s": round(wall.check_s, 3),
            "twin_reject_ahead_s": None if wall.ahead_s is None else round(wall.ahead_s, 2)}


def bench_random(n: int = 500, track: str = "grand_tour", workers: int | None = None, seed: int = 0, progress=None) -> dict:
    """Rollouts with parameters drawn uniformly over the full ranges: nothing may raise or go non-finite."""
    rng = np.random.default_rng(seed)
    jobs = [(random_params(rng), 2.0) for _ in range(n)]
    t0 = time.perf_counter()
    res = rollout_many(RolloutConfig(track=track), jobs, workers, progress=progress)
    wall = time.perf_counter() - t0
    finite = sum(all(np.isfinite(v) for v in r.metrics.values()) for r in res)
    return {
        "track": track,
        "rollouts": n,
        "finite_metrics": int(finite),
        "crashed": int(sum(r.crashed for r in res)),
        "solver_failures": int(sum(r.solver_failures for r in res)),
        "rollouts_with_solver_failures": int(sum(r.solver_failures > 0 for r in res)),
        "solves": int(sum(r.solves for r in res)),
        "wall_s": round(wall, 1),
        "rollouts_per_s": round(n / wall, 2),
    }


def bench_rollouts(n: int = 16, track: str = "grand_tour", workers: int | None = None, engines=("local", "ray"),
                   run_dir: str | None = None) -> dict:
    """Rollouts per second (training protocol, distinct parameter sets) for each engine, in one run, and the ratio.

    ``ray`` is measured when Ray is installed (a local Ray instance with ``workers`` CPUs; its start-up is timed
    apart). ``run_dir``: also the mean per-step split grpo-mpc logged there (generation, rollouts, update).
    """
    import importlib.util

    from robotxr1_cli.env.ray_pool import make_pool

    workers = workers or default_workers()
    cfg = RolloutConfig(track=track)
    jobs = [({"v_max": 2.0 + 0.25 * i}, None) for i in range(n)]
    out: dict = {"track": track, "rollouts": n, "workers": workers}
    for engine in engines:
        if engine == "ray" and importlib.util.find_spec("ray") is None:
            out["ray"] = "not installed (pip install 'robotxr1-cli[ray]')"
            continue
        t0 = time.perf_counter()
        with make_pool(engine, cfg, workers) as pool:
            pool.map([({}, None)] * workers)  # start the workers and build their MPCs
            ready = time.perf_counter()
            res = pool.map_safe(jobs, timeout=600)
            wall = time.perf_counter() - ready
        out[f"{engine}_start_s"] = round(ready - t0, 2)
        out[f"{engine}_rollouts_per_s"] = round(sum(r is not None for r in res) / wall, 3)
        out[f"{engine}_abstained"] = sum(r is None for r in res)
    if "local_rollouts_per_s" in out and "ray_rollouts_per_s" in out:
        out["ray_over_local"] = round(out["ray_rollouts_per_s"] / out["local_rollouts_per_s"], 3)
    if run_dir:
        out |= step_split(run_dir)
    return out


def step_split(run_dir: str) -> dict:
    """The mean seconds per step grpo-mpc logged in ``run_dir/metrics.jsonl``: generation, rollouts, update."""
    import json
    from pathlib import Path

    from robotxr1_cli.errors import BadData

    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise BadData(f"{path} not found; pass --run the folder of a grpo-mpc run")
    rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    out: dict = {"run_steps": len(rows)}
    for k in ("step_seconds", "generation_seconds", "rollout_seconds", "update_seconds", "rollout_share"):
        vals = [r[k] for r in rows if isinstance(r.get(k), (int, float))]
        out[f"run_{k}_mean"] = round(float(np.mean(vals)), 3) if vals else None
    return out


# Answers to "drive smoothly" whose order a driver can tell: a smoothing set (the memories teacher's) should score
# better than doing nothing, and letting the car accelerate and corner harder should not.
SMOOTH_ANSWERS: dict[str, dict] = {
    "default": {},
    "smoothing": {"alat_max": 3.0, "a_min": -2.0, "v_max": 3.6, "qac": 1.0},
    "harder": {"a_max": 20.0, "a_min": -20.0, "alat_max": 15.0},
    "crawl": {"v_min": 1.0, "v_max": 1.5},
}
SMOOTH_CONVENTIONS = ("E_S_lat", "E_S_imu", "E_S_ax")


def bench_smooth_reward(tracks: tuple[str, ...], workers: int | None = None, protocol: str = "train") -> dict:
    """Each E_S convention as a training reward: every ``SMOOTH_ANSWERS`` set driven on each track.

    Per track and convention: the improvement of each answer over the default, and whether the convention ranks
    them as a driver would (smoothing better than the default, harder not better). ``rows`` holds the errors.
    """
    from robotxr1_cli.env.families import ensure
    from robotxr1_cli.env.metrics import CRASH_PENALTY

    ensure(tracks)
    names = list(SMOOTH_ANSWERS)
    jobs = [(SMOOTH_ANSWERS[a], None, t) for t in tracks for a in names]
    res = rollout_many(RolloutConfig(track=tracks[0], protocol=protocol), jobs, workers)
    rows: list[dict] = []
    verdicts: list[dict] = []
    for i, t in enumerate(tracks):
        drives = dict(zip(names, res[i * len(names):(i + 1) * len(names)]))
        for a, r in drives.items():
            rows.append({"track": t, "answer": a, "crashed": bool(r.crashed), "mean_speed": round(r.metrics["mean_speed"], 3),
                         **{c: round(r.metrics[c], 4) for c in SMOOTH_CONVENTIONS}})
        for c in SMOOTH_CONVENTIONS:
            base = drives["default"].metrics[c]
            imp = {a: (round(100 * (base - drives[a].metrics[c]) / base, 1) if 0 < base < CRASH_PENALTY else None)
                   for a in names if a != "default"}
            ok = imp["smoothing"] is not None and imp["smoothing"] > 0 and imp["harder"] is not None and imp["harder"] <= 0
            verdicts.append({"track": t, "convention": c, "improvement_pct": imp, "ranks_like_a_driver": ok})
    agree = {c: sum(bool(v["ranks_like_a_driver"]) for v in verdicts if v["convention"] == c) for c in SMOOTH_CONVENTIONS}
    return {"protocol": protocol, "tracks": list(tracks), "answers": SMOOTH_ANSWERS, "rows": rows, "verdicts": verdicts,
            "tracks_ranked_like_a_driver": agree}


# CasADi's QP solvers that ship inside its wheel, with settings for an exact-as-possible answer; HPIPM is the MPC's
QP_SOLVERS: dict[str, dict] = {
    "hpipm": {},  # the MPC's own instance and options, through CasADi's conic
    "hpipm-direct": {},  # the same HPIPM and options called directly (env/qp_direct.py), structures built once
    "osqp": {"osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "verbose": False, "polish": True}, "warm_start_primal": True},
    "qpoases": {"printLevel": "none", "sparse": True},
    "proxqp": {"proxqp": {"eps_abs": 1e-9}},
}


def record_qps(cfg: RolloutConfig, param_sets: list[dict], per_set: int) -> tuple[Roller, list[dict]]:
    """The first ``per_set`` QPs the MPC solves in a rollout of each parameter set (inputs with warm starts)."""
    roller = Roller(cfg)
    mpc, limit = roller.mpc, [0]
    qps: list[dict] = []
    solve_one = mpc._iterate

    def recording(X, U, x0):
        if len(qps) < limit[0]:
            qps.append({k: np.array(v, copy=True) if isinstance(v, np.ndarray) else v
                        for k, v in mpc.qp_inputs(X, U, x0).items()})
        return solve_one(X, U, x0)

    mpc._iterate = recording  # type: ignore[method-assign]
    direct, mpc.direct = mpc.direct, None  # through conic: its multipliers are the other solvers' dual warm start
    try:
        for i, p in enumerate(param_sets):
            limit[0] = (i + 1) * per_set
            roller.run(p)
    finally:
        del mpc._iterate
        mpc.direct = direct
    return roller, qps


def _time_direct(mpc, qps: list[dict]) -> tuple[list[float], list[np.ndarray], int]:
    """HPIPM called directly on each QP: the C call alone is timed, as in the MPC, where ``qp_data`` writes
    straight into its buffers (here the recorded inputs are converted to arrays beforehand)."""
    from robotxr1_cli.env.qp_direct import LayoutError, why_not
    from robotxr1_cli.errors import BadConfig

    d = mpc.direct
    if d is None:
        raise BadConfig(f"hpipm-direct is not available here: {why_not.get('hpipm', 'not built')}; "
                        "drop --solver hpipm-direct")
    ms, xs, fails = [], [], 0
    for q in qps:
        try:
            args, w, _ = d.prepare(q)
        except LayoutError as e:
            raise BadConfig(f"{e}: record the QPs with this MPC") from None
        t = time.perf_counter()
        status = d.call(args)
        ms.append((time.perf_counter() - t) * 1e3)
        fails += int(status not in (0, 2) or not np.all(np.isfinite(w)))
        xs.append(w)
    return ms, xs, fails


def bench_qp(track: str = "grand_tour", solvers: tuple[str, ...] = tuple(QP_SOLVERS), per_set: int = 150,
             seed: int = 0) -> dict:
    """Each solver on the same QPs (the default's and the stress sets' first ``per_set`` from a rollout): time per QP
    (median, p95), failures, and how far its answer lies from HPIPM's (the MPC's solver, to its 1e-5 tolerance)."""
    import casadi as ca

    from robotxr1_cli.errors import BadConfig

    bad = [s for s in solvers if s not in QP_SOLVERS]
    if bad:
        raise BadConfig(f"unknown QP solver '{bad[0]}'; use {', '.join(QP_SOLVERS)}")
    rng = np.random.default_rng(seed)
    sets = [{}, {"v_min": -2.0, "v_max": -1.0}, {"qn": 0.0, "track_safety_margin": 0.9}] + [random_params(rng)]
    roller, qps = record_qps(RolloutConfig(track=track), sets, per_set)
    mpc = roller.mpc
    sparsity = {"h": mpc.qp_data.sparsity_out(0), "a": mpc.qp_data.sparsity_out(2)}
    reference = None
    rows: list[dict] = []
    medians: list[float] = []
    for name in ("hpipm",) + tuple(s for s in solvers if s != "hpipm"):
        if name == "hpipm-direct":
            ms, xs, fails = _time_direct(mpc, qps)
        else:
            qp = mpc.qp if name == "hpipm" else ca.conic("bench_" + name, name, sparsity,
                                                          QP_SOLVERS[name] | {"error_on_fail": False})
            ms, xs, fails = [], [], 0
            for q in qps:
                t = time.perf_counter()
                try:
                    sol = qp(**q)
                    ok = bool(qp.stats().get("success", True)) or qp.stats().get("return_status") == 2
                except RuntimeError:
                    sol, ok = None, False
                ms.append((time.perf_counter() - t) * 1e3)
                x = np.asarray(sol["x"]).ravel() if sol is not None else np.full(mpc.nw, np.nan)
                fails += int(not ok or not np.all(np.isfinite(x)))
                xs.append(x)
        if reference is None:
            reference = xs
        dx = np.array([np.max(np.abs(x - r)) for x, r in zip(xs, reference, strict=True)])
        medians.append(float(np.median(ms)))
        rows.append({"solver": name, "qps": len(qps), "ms_median": round(medians[-1], 3),
                     "ms_p95": round(float(np.percentile(ms, 95)), 3), "failures": fails,
                     "dx_median": float(np.nanmedian(dx)) if np.isfinite(dx).any() else None,
                     "dx_max": float(np.nanmax(dx)) if np.isfinite(dx).any() else None,
                     "within_1e-3": int(np.sum(dx <= 1e-3))})
    for r, m in zip(rows, medians, strict=True):
        r["speed_vs_hpipm"] = round(medians[0] / m, 2) if m > 0 else None
    if rows and rows[0]["solver"] == "hpipm" and "hpipm" not in solvers:
        rows = rows[1:]
    return {"track": track, "qps": len(qps), "parameter_sets": len(sets), "solvers": rows}
