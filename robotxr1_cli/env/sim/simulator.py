"""The Simulator: plant stepping, Frenet odometry, IMU, wall collisions, laps.

One ``step`` advances one controller period (50 ms at 20 Hz) with the
command held, in five compiled 10 ms chunks of RK4 at 2 ms. The steering
command goes through the race stack's delay buffer (50 ms: one period). Sensor samples
come out at 50 Hz (every 20 ms of simulated time), as the race stack
publishes them. Everything is deterministic; the seed only drives the
optional odometry noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from robotxr1_cli.env import codegen
from robotxr1_cli.env.sim.dynamics import build_chunk
from robotxr1_cli.env.sim.vehicle import VehicleParams, load_vehicle

CHUNK_S = 0.01  # one compiled plant call [s]
RK4_STEP_S = 0.002  # integration step inside a chunk [s]
SAMPLE_EVERY = 2  # chunks per sensor sample
SAMPLE_HZ = 1.0 / (CHUNK_S * SAMPLE_EVERY)  # 50 Hz, the race stack's odometry rate
# sample fields, in column order
# ax: the speed loop's acceleration; ay: dvy/dt (lateral, no centripetal term); ay_c: vx * yaw rate (centripetal)
FIELDS = ("t", "s", "d", "s_speed", "d_speed", "heading_error", "ax", "ay", "x", "y", "yaw", "vx", "delta", "collision",
          "laps", "ay_c")
COL = {name: i for i, name in enumerate(FIELDS)}


@dataclass
class SimConfig:
    """Simulator settings: vehicle preset, control rate (Hz), odometry noise on n (m, standard deviation), seed."""

    vehicle: str = "nuc2"
    control_hz: float = 20.0
    odom_noise_std: float = 0.0  # [m] noise on the controller's view of n (0: exact)
    seed: int = 0
    # what a wall contact does. "stop": the car stops there for good (the training reward's rollouts, where a crash
    # scores the penalty). "halt": the F1TENTH simulator's rule (first_ttc_actions): speeds, yaw rate and steering are
    # zeroed and the simulation goes on, so a car that can drive away loses only the time it stood
    contact: str = "stop"

    def __post_init__(self):
        if self.contact not in ("stop", "halt"):
            raise ValueError(f"contact must be 'stop' or 'halt', got {self.contact!r}")


def _plant(vp: VehicleParams, chunks: int):
    return codegen.mark(_plant_on(vp, chunks, codegen.enabled()))


@lru_cache(maxsize=8)
def _plant_on(vp: VehicleParams, chunks: int, generated: bool):
    """The plant chunk, compiled to C (``env/codegen.py``; ``generated`` keys the cache: RXR_CODEGEN as it was)."""
    return codegen.compiled(build_chunk(vp, h=RK4_STEP_S, substeps=int(round(CHUNK_S / RK4_STEP_S)), chunks=chunks))


class Simulator:
    """One car on a track: the plant stepped one control period at a time, with 50 Hz samples (columns: FIELDS)."""

    def __init__(self, track, cfg: SimConfig | None = None, vehicle: VehicleParams | None = None):
        self.track = track
        self.cfg = cfg or SimConfig()
        self.vp = vehicle or load_vehicle(self.cfg.vehicle)
        self.chunks = int(round(1.0 / self.cfg.control_hz / CHUNK_S))
        self.steer_delay_steps = int(round(self.vp.steer_delay_s * self.cfg.control_hz))  # whole control periods
        plant = _plant(self.vp, self.chunks)
        # the compiled path calls it on numpy buffers (no DM per call); RXR_CODEGEN=0 keeps the path before it
        self.plant = codegen.Buffered(plant) if codegen.enabled() else plant
        half_l, half_w = self.vp.length / 2, self.vp.width / 2
        self._corners = np.array([[half_l, half_w], [half_l, -half_w], [-half_l, half_w], [-half_l, -half_w]])
        self.reset()

    # ------------------------------------------------------------------
    def reset(self, s: float = 0.0, n: float = 0.0, v: float = 0.0, heading_error: float = 0.0):
        """Put the car at ``s`` (m) and offset ``n`` (m) from the raceline at speed ``v`` (m/s), steering straight.

        ``heading_error`` (rad) is relative to the raceline's heading; time, samples, progress and crash restart.
        """
        tr = self.track
        x, y = tr.frenet_to_cartesian(s, n)
        yaw = float(tr.psi_at(s)) + heading_error
        self.x = np.array([float(x), float(y), yaw, v, 0.0, 0.0, 0.0])
        self.rng = np.random.default_rng(self.cfg.seed)
        self.t_chunks = 0
        self.s = float(tr.wrap(s))
        self.n = float(n)
        self.progress = 0.0  # unwrapped distance along s since reset
        self.collided = False
        self.contacts = 0  # wall contacts so far ("halt": each run of touching steps counts once)
        self.contact_s = 0.0  # simulated seconds the car stood at a wall ("halt")
        self._touching = False
        self.samples: list[np.ndarray] = []
        self._steer_queue = [0.0] * self.steer_delay_steps

    _STATE = ("x", "t_chunks", "s", "n", "progress", "collided", "contacts", "contact_s", "_touching", "_steer_queue")

    def snapshot(self) -> dict:
        """The car's whole dynamic state (no samples): ``restore`` on a simulator of the same track drives on from it."""
        snap = {k: getattr(self, k) for k in self._STATE}
        snap["x"], snap["_steer_queue"] = self.x.copy(), list(self._steer_queue)
        snap["rng"] = self.rng.bit_generator.state
        return snap

    def restore(self, snap: dict) -> None:
        """Continue from a ``snapshot`` (of this or another simulator of the same track and vehicle); no samples."""
        for k in self._STATE:
            setattr(self, k, snap[k])
        self.x, self._steer_queue = np.array(snap["x"], dtype=float), list(snap["_steer_queue"])
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = snap["rng"]
        self.samples = []

    @property
    def time(self) -> float:
        return self.t_chunks * CHUNK_S

    @property
    def laps(self) -> float:
        return self.progress / self.track.length

    def frenet_state(self) -> np.ndarray:
        """[s, n, alpha, v, delta] for the MPC (heading error relative to the raceline)."""
        alpha = self.x[2] - float(self.track.psi_at(self.s))
        alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
        n = self.n
        if self.cfg.odom_noise_std > 0:
            n += self.rng.normal(0.0, self.cfg.odom_noise_std)
        return np.array([self.s, n, alpha, self.x[3], self.x[6]])

    def _collides(self, s, n, alpha) -> np.ndarray:
        tr = self.track
        c, sn = np.cos(alpha), np.sin(alpha)
        cn = n[:, None] + self._corners[None, :, 0] * sn[:, None] + self._corners[None, :, 1] * c[:, None]
        left, right = tr.d_left_at(s), tr.d_right_at(s)
        return np.any((cn > left[:, None]) | (cn < -right[:, None]), axis=1)

    def step(self, v_cmd: float, delta_cmd: float, a_ff: float = 0.0, record: bool = True) -> bool:
        """Advance one control period. Returns False once the car hit a wall (it then stands still)."""
        if self.collided:
            self.t_chunks += self.chunks
            return False
        # the steering command reaches the servo through the race stack's delay buffer
        self._steer_queue.append(float(delta_cmd))
        delta_cmd = self._steer_queue.pop(0)
        xs, imu = self.plant(self.x, [v_cmd, delta_cmd, a_ff])
        xs, imu = np.asarray(xs), np.asarray(imu)
        if not np.all(np.isfinite(xs)):  # numerical blow-up counts as a crash, never an exception
            self.collided = True
            self.contacts += 1
            self.x[3:6] = 0.0
            self.t_chunks += self.chunks
            return False
        tr = self.track
        s, n = tr.cartesian_to_frenet(xs[0], xs[1], s_guess=self.s, window=3.0)  # one guess for the period's points
        psi = tr.psi_at(s)
        e = (xs[2] - psi + np.pi) % (2 * np.pi) - np.pi
        hit = self._collides(s, n, e)
        ds = np.diff(np.concatenate([[self.s], s]))
        ds = (ds + tr.length / 2) % tr.length - tr.length / 2
        prog = self.progress + np.cumsum(ds)
        first_hit = int(np.argmax(hit)) if hit.any() else self.chunks
        if self.cfg.contact == "halt":
            return self._step_halting(xs, imu, s, n, e, prog, first_hit, record)
        for j in range(self.chunks):
            self.t_chunks += 1
            if record and self.t_chunks % SAMPLE_EVERY == 0:
                self.samples.append(self._sample(self.t_chunks, s[j], n[j], xs[3, j], xs[4, j], e[j], imu[0, j],
                                                 imu[1, j], xs[0, j], xs[1, j], xs[2, j], xs[6, j], j >= first_hit,
                                                 prog[j] / tr.length, imu[2, j]))
            if j == first_hit:
                break
        k = min(first_hit, self.chunks - 1)
        self.x = xs[:, k].copy()
        self.s, self.n, self.progress = float(s[k]), float(n[k]), float(prog[k])
        if first_hit < self.chunks:
            if record and self.samples:
                self.samples[-1][COL["collision"]] = 1.0
            self.collided = True
            self.x[3:6] = 0.0  # the race stack's simulator stops the car on collision
            self.t_chunks += self.chunks - 1 - first_hit
            return False
        return True

    def _sample(self, t_chunks: int, s, n, vx, vy, e, ax, ay, x, y, yaw, delta, collided: bool, laps, ay_c):
        ce, se = np.cos(e), np.sin(e)
        return np.array([t_chunks * CHUNK_S, s, n, vx * ce - vy * se, vx * se + vy * ce, e, ax, ay, x, y, yaw, vx, delta,
                         float(collided), laps, ay_c])

    def _step_halting(self, xs, imu, s, n, e, prog, first_hit: int, record: bool) -> bool:
        """The F1TENTH rule: at a contact the car halts where it last stood free (speeds, yaw rate, steering 0)."""
        free = min(first_hit, self.chunks)
        tr = self.track
        for j in range(free):  # the free part of the period, as integrated
            self.t_chunks += 1
            if record and self.t_chunks % SAMPLE_EVERY == 0:
                self.samples.append(self._sample(self.t_chunks, s[j], n[j], xs[3, j], xs[4, j], e[j], imu[0, j], imu[1, j],
                                                 xs[0, j], xs[1, j], xs[2, j], xs[6, j], False, prog[j] / tr.length,
                                                 imu[2, j]))
        if free == self.chunks:
            self.x = xs[:, -1].copy()
            self.s, self.n, self.progress = float(s[-1]), float(n[-1]), float(prog[-1])
            self._touching = False
            return True
        if free > 0:  # halt at the last state before the contact
            self.x = xs[:, free - 1].copy()
            self.s, self.n, self.progress = float(s[free - 1]), float(n[free - 1]), float(prog[free - 1])
        self.x[3:7] = 0.0  # vx, vy, yaw rate, steering
        if not self._touching:
            self.contacts += 1
        self._touching = True
        e0 = float((self.x[2] - tr.psi_at(self.s) + np.pi) % (2 * np.pi) - np.pi)
        for _ in range(self.chunks - free):  # the rest of the period the car stands at the wall
            self.t_chunks += 1
            self.contact_s += CHUNK_S
            if record and self.t_chunks % SAMPLE_EVERY == 0:
                self.samples.append(self._sample(self.t_chunks, self.s, self.n, 0.0, 0.0, e0, 0.0, 0.0, self.x[0],
                                                 self.x[1], self.x[2], 0.0, True, self.progress / tr.length, 0.0))
        return True

    def trace(self) -> np.ndarray:
        """The recorded samples as one array: a row per 50 Hz sample, a column per FIELDS entry."""
        return np.vstack(self.samples) if self.samples else np.zeros((0, len(FIELDS)))
