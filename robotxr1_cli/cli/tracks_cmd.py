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
    name: str = typer.Option("oval", "--name", help="The oval's name (without --family)."),
    straight: float = typer.Option(8.0, help="Oval: length of each straight [m]."),
    radius: float = typer.Option(3.0, help="Oval: centerline radius of the turns [m]."),
    width: float = typer.Option(2.6, help="Oval: track width [m]."),
    v_top: float = typer.Option(8.0, help="Oval: top speed of the raceline's speed profile [m/s]."),
    a_lat: float = typer.Option(7.0, help="Oval: lateral acceleration of the speed profile [m/s^2]."),
    family: str = typer.Option(None, "--family", help="Generate COUNT closed tracks of a family instead of an oval: "
                               "hairpins, chicanes, sweepers or mixed (each drawn from its own seed, NAME-i)."),
    count: int = typer.Option(4, "--count", min=1, help="With --family: how many tracks."),
    start: int = typer.Option(0, "--start", min=0, help="With --family: the first index (a held-out set starts high)."),
    plot: Path = typer.Option(None, "--plot", help="With --family: a folder for a PNG of each track."),
    force: bool = typer.Option(False, "--force", help="With --family: write tracks that exist already again."),
    out: Path = typer.Option(None, "--out", help="Tracks folder (default: ~/.rxr/tracks)."),
):
    """Generate tracks with a minimum-curvature raceline computed by rxr: an oval, or a family of circuits."""
    from robotxr1_cli.env.tracks import read_waypoints_file, user_tracks_dir

    if family is None:
        from robotxr1_cli.env.trackgen import OvalSpec, generate_oval, write_generated

        spec = OvalSpec(straight=straight, radius=radius, width=width, v_top=v_top, a_lat=a_lat)
        path = write_generated(generate_oval(spec), (out or user_tracks_dir()) / name)
        t = read_waypoints_file(path, name).summary()
        console.print(f"wrote {path}: raceline {t['raceline_m']} m, centerline {t['centerline_m']} m")
        return
    from rich.table import Table

    from robotxr1_cli.env.families import write_family
    from robotxr1_cli.errors import BadConfig

    oval_options = {"--name": (name, "oval"), "--straight": (straight, 8.0), "--radius": (radius, 3.0),
                    "--width": (width, 2.6), "--v-top": (v_top, 8.0), "--a-lat": (a_lat, 7.0)}
    given = [flag for flag, (v, default) in oval_options.items() if v != default]
    if given:
        raise BadConfig(f"{', '.join(given)} shape an oval; a family draws its own shapes (drop them with --family)")

    table = Table(title=f"family {family}, tracks {start}-{start + count - 1}")
    for col in ("name", "raceline [m]", "width [m]", "tightest turn [1/m]", "raceline speed [m/s]", "file"):
        table.add_column(col)
    for path in write_family(family, count, start, out, force):
        tr = read_waypoints_file(path)
        t = tr.summary()
        table.add_row(tr.name, f"{t['raceline_m']:.1f}", f"{t['width_min_m']:.2f}", f"{t['kappa_max']:.2f}",
                      f"{t['v_min_mps']:.1f}-{t['v_max_mps']:.1f}", str(path))
        if plot:
            from robotxr1_cli.eval.plots import plot_track

            plot_track(tr, plot / f"{tr.name}.png")
    console.print(table)
    spec = f"family:{family}:{count}" + (f":{start}" if start else "")
    console.print(f"train on them with `rxr grpo-mpc --track {spec}`"
                  + (f" (with RXR_TRACK_PATH={out}: the tracks are there, not in the tracks folder)" if out else ""))
