from __future__ import annotations

from pathlib import Path

import typer

from robotxr1_cli.cli.console import console

app = typer.Typer(help="List, inspect, import and generate tracks.", no_args_is_help=True)

TRACK_DIR_HELP = "Extra folder to search for tracks (also: RXR_TRACK_PATH)."


@app.command("list")
def list_(track_dir: list[Path] = typer.Option(None, "--track-dir", help=TRACK_DIR_HELP)):
    """Tracks found on the search path, with their size."""
    from rich.table import Table

    from robotxr1_cli.env.tracks import list_tracks, load_track

    table = Table(title="tracks")
    for col in ("name", "raceline [m]", "centerline [m]", "width [m]", "raceline speed [m/s]", "file"):
        table.add_column(col)
    for name, path in list_tracks(track_dir).items():
        t = load_track(name, track_dir).summary()
        table.add_row(name, f"{t['raceline_m']:.1f}", f"{t['centerline_m']:.1f}", f"{t['width_min_m']:.2f}-{t['width_max_m']:.2f}",
                      f"{t['v_min_mps']:.1f}-{t['v_max_mps']:.1f}", str(path))
    console.print(table)


@app.command()
def show(
    name: str = typer.Argument(..., help="Track name (see `rxr tracks list`) or a global_waypoints.json path."),
    plot: Path = typer.Option(None, "--plot", help="Write a PNG with walls, centerline and raceline."),
    track_dir: list[Path] = typer.Option(None, "--track-dir", help=TRACK_DIR_HELP),
):
    """Print a track's geometry; optionally plot it."""
    from robotxr1_cli.env.tracks import load_track

    t = load_track(name, track_dir)
    for k, v in t.summary().items():
        console.print(f"[bold]{k:>14}[/]  {v}")
    if plot:
        from robotxr1_cli.eval.plots import plot_track

        plot_track(t, plot)
        console.print(f"wrote {plot}")


@app.command("import")
def import_(
    file: Path = typer.Argument(..., help="A race-stack global_waypoints.json."),
    name: str = typer.Option(..., "--name", help="Name to store it under."),
    dest: Path = typer.Option(None, "--dest", help="Tracks folder to copy into (default: ~/.rxr/tracks, or $RXR_HOME/tracks)."),
    speed_scaling: Path = typer.Option(None, "--speed-scaling", help="The map's speed_scaling.yaml (default: the one beside FILE; without one, the race stack's 0.5)."),
):
    """Check a race-stack track file and copy it onto the search path, with the speed scaling the race stack drives it at."""
    from robotxr1_cli.env.tracks import import_track

    out, scaling = import_track(file, name, dest, speed_scaling)
    console.print(f"imported '{name}' -> {out}; {scaling}")


@app.command()
def generate(
    name: str = typer.Option("oval", "--name"),
    straight: float = typer.Option(8.0, help="Length of each straight [m]."),
    radius: float = typer.Option(3.0, help="Centerline radius of the turns [m]."),
    width: float = typer.Option(2.6, help="Track width [m]."),
    v_top: float = typer.Option(8.0, help="Top speed of the raceline's speed profile [m/s]."),
    a_lat: float = typer.Option(7.0, help="Lateral acceleration of the speed profile [m/s^2]."),
    out: Path = typer.Option(None, "--out", help="Tracks folder (default: ~/.rxr/tracks)."),
):
    """Generate an oval with a minimum-curvature raceline computed by rxr."""
    from robotxr1_cli.env.trackgen import OvalSpec, generate_oval, write_generated
    from robotxr1_cli.env.tracks import read_waypoints_file, user_tracks_dir

    spec = OvalSpec(straight=straight, radius=radius, width=width, v_top=v_top, a_lat=a_lat)
    path = write_generated(generate_oval(spec), (out or user_tracks_dir()) / name)
    t = read_waypoints_file(path, name).summary()
    console.print(f"wrote {path}: raceline {t['raceline_m']} m, centerline {t['centerline_m']} m")
