"""PNG plots: tracks, and eval-control's per-behaviour trajectories and speed profiles."""

from __future__ import annotations

from pathlib import Path

from robotxr1_cli.env.sim.simulator import COL
from robotxr1_cli.files import atomic_path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_track(ax, track):
    left, right = track.walls_xy()
    ax.plot(left[:, 0], left[:, 1], "k-", lw=1.2)
    ax.plot(right[:, 0], right[:, 1], "k-", lw=1.2)
    c = track.centerline_xy()
    ax.plot(c[:, 0], c[:, 1], "--", color="0.55", lw=0.9, label="centerline")
    ax.plot(track.x, track.y, "-", color="tab:red", lw=0.9, alpha=0.7, label="raceline")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def plot_track(track, path) -> None:
    """Plot a track to PNG ``path``: walls, centerline, and the raceline coloured by its speed, with s = 0 marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 6))
    _draw_track(ax, track)
    sc = ax.scatter(track.x[::10], track.y[::10], c=track.vx[::10], s=6, cmap="viridis", zorder=3)
    fig.colorbar(sc, ax=ax, label="raceline speed [m/s]")
    ax.plot(*track.frenet_to_cartesian(0.0, 0.0), "o", color="tab:red", ms=7, label="s = 0")
    ax.set_title(f"{track.name}: raceline {track.length:.1f} m, centerline {track.centerline_length:.1f} m")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130)
    plt.close(fig)


def plot_behaviour(track, behaviour: str, prompts: list, path) -> None:
    """Left: the first prompt's trajectory coloured by speed. Right: s-speed over s for every prompt."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1, 1.3]})
    _draw_track(a1, track)
    first = prompts[0]
    tr = first.trace
    if tr is not None and len(tr):
        sc = a1.scatter(tr[:, COL["x"]], tr[:, COL["y"]], c=tr[:, COL["s_speed"]], s=5, cmap="plasma", zorder=3)
        fig.colorbar(sc, ax=a1, label="s-speed [m/s]")
    a1.set_title(f"{behaviour}: \"{first.prompt}\"", fontsize=9)
    base = first.base_trace
    if base is not None and len(base):
        a2.plot(base[:, COL["s"]], base[:, COL["s_speed"]], ".", color="0.6", ms=2, label="default parameters")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, p in enumerate(prompts):
        tr = p.trace
        col = colors[i % len(colors)]
        if tr is not None and len(tr):
            err = f"{p.error:.3f}" + (f", {p.contacts} wall contacts" if p.contacts else "")
            a2.plot(tr[:, COL["s"]], tr[:, COL["s_speed"]], ".", color=col, ms=2, label=f"{p.prompt[:38]} ({err})")
        if behaviour in ("speed", "reverse"):
            a2.axhline(p.reference, color=col, ls="--", lw=0.8)
    a2.set_xlabel("s along the raceline [m]")
    a2.set_ylabel("s-speed [m/s]")
    a2.set_title("speed over s (dashed: request)", fontsize=9)
    a2.legend(fontsize=7, loc="best", markerscale=4)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def plot_eval(report, track, out_dir) -> list[Path]:
    """One PNG per behaviour of an eval-control report (``ControlReport``, run with keep_traces)."""
    out_dir = Path(out_dir)
    paths = []
    for b in report.behaviours:
        p = out_dir / f"{b}.png"
        plot_behaviour(track, b, report.prompts_of(b), p)
        paths.append(p)
    return paths


def plot_xy(track, xy, path, title: str = "") -> Path:
    """The track with a driven trajectory (x, y rows) on it."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 7))
    _draw_track(ax, track)
    if len(xy):
        ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", lw=1.2, label="driven")
        ax.plot(xy[-1, 0], xy[-1, 1], "o", color="tab:blue")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    path = Path(path)
    with atomic_path(path, suffix=path.suffix or ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
