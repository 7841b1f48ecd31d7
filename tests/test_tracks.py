import json
from pathlib import Path

import numpy as np
import pytest

from robotxr1_cli.env.tracks import import_track, load_track, read_waypoints_file
from robotxr1_cli.errors import BadTrack, TrackNotFound


def test_loader_on_race_stack_tracks(grand_tour, circle):
    # lengths measured from the files (the paper's track lengths)
    assert grand_tour.length == pytest.approx(76.5, abs=0.1)
    assert grand_tour.centerline_length == pytest.approx(86.3, abs=0.2)
    w = grand_tour.d_left + grand_tour.d_right
    assert w.min() == pytest.approx(2.23, abs=0.02)
    assert grand_tour.vx.min() == pytest.approx(3.9, abs=0.05) and grand_tour.vx.max() == pytest.approx(11.3, abs=0.05)
    assert circle.length == pytest.approx(22.5, abs=0.1)
    assert circle.centerline_length == pytest.approx(30.5, abs=0.2)


def test_perfect_raceline_tracking_gives_the_geometric_E_C(grand_tour):
    # geometry alone gives E_C = 0.713 on the Grand Tour
    e = grand_tour.centerline_distance(grand_tour.s, 0.0)
    assert np.sqrt(np.mean(e**2)) == pytest.approx(0.713, abs=0.002)


@pytest.mark.parametrize("name", ["grand_tour", "circle", "oval"])
def test_frenet_round_trip(name, request):
    track = request.getfixturevalue(name)
    rng = np.random.default_rng(0)
    s = rng.uniform(0, track.length, 300)
    n = rng.uniform(-0.4, 0.4, 300)
    x, y = track.frenet_to_cartesian(s, n)
    s2, n2 = track.cartesian_to_frenet(x, y)
    ds = (s2 - s + track.length / 2) % track.length - track.length / 2
    assert np.abs(ds).max() < 5e-3
    assert np.abs(n2 - n).max() < 1e-3
    # the local search used by the simulator agrees with the global one
    s3, n3 = track.cartesian_to_frenet(x, y, s_guess=s + 0.5)
    assert np.allclose(s3, s2) and np.allclose(n3, n2)
    # the simulator's case, one guess for a step's few points (read as one window), gives the global answer to the bit,
    # also where the window would wrap past the start line
    for s0 in (*rng.uniform(5, track.length - 5, 40), 0.2, track.length - 0.2):
        ss = s0 + np.linspace(0.0, 0.12, 5)
        px, py = track.frenet_to_cartesian(ss, rng.uniform(-0.4, 0.4, 5))
        sa, na = track.cartesian_to_frenet(px, py, s_guess=np.full(5, s0))
        sb, nb = track.cartesian_to_frenet(px, py)
        assert np.array_equal(sa, sb) and np.array_equal(na, nb)
        assert all(np.array_equal(a, b) for a, b in zip((sa, na), _numpy_refine(track, px, py, sa)))


def _numpy_refine(track, x, y, s_near):
    """The projection refined as numpy arrays (rxr's first implementation), from the table point nearest s_near:
    Track._refine, in plain floats, must give the same numbers to the bit."""
    m = len(track.s) - 1
    k = np.round(s_near / track.length * m).astype(int) % m
    # the table point nearest each point among k-2..k+2 (s_near is within a table step of the answer)
    near = np.stack([(k + d) % m for d in (-2, -1, 0, 1, 2)])
    k = near[np.argmin((track.x[near] - x) ** 2 + (track.y[near] - y) ** 2, axis=0), np.arange(len(x))]
    best = np.full(len(x), np.inf)
    s_out, n_out = np.empty(len(x)), np.empty(len(x))
    for a in ((k - 1) % m, k):
        b = a + 1
        px, py = track.x[a], track.y[a]
        tx, ty = track.x[b] - px, track.y[b] - py
        seg2 = tx * tx + ty * ty
        t = np.clip(((x - px) * tx + (y - py) * ty) / seg2, 0.0, 1.0)
        ex, ey = x - (px + t * tx), y - (py + t * ty)
        d2 = ex * ex + ey * ey
        better = d2 < best
        best = np.where(better, d2, best)
        s_out = np.where(better, track.s[a] + t * (track.s[b] - track.s[a]), s_out)
        n_out = np.where(better, (tx * ey - ty * ex) / np.sqrt(seg2), n_out)
    return np.mod(s_out, track.length), n_out


def test_wall_and_centerline_distances(grand_tour):
    s = 10.0
    dl, dr = grand_tour.wall_distances(s, 0.0)
    assert dl == pytest.approx(grand_tour.d_left_at(s)) and dr == pytest.approx(grand_tour.d_right_at(s))
    dl2, dr2 = grand_tour.wall_distances(s, 0.2)
    assert dl2 == pytest.approx(dl - 0.2) and dr2 == pytest.approx(dr + 0.2)
    # on the centerline both walls are equally far
    c = grand_tour.center_offset_at(s)
    a, b = grand_tour.wall_distances(s, c)
    assert a == pytest.approx(b) and grand_tour.centerline_distance(s, c) == pytest.approx(0.0)


def test_missing_track_says_how_to_import():
    with pytest.raises(TrackNotFound, match="rxr tracks import"):
        load_track("no_such_track")


def test_bad_file_is_rejected(tmp_path):
    f = tmp_path / "global_waypoints.json"
    f.write_text(json.dumps({"something": 1}))
    with pytest.raises(BadTrack, match="global_traj_wpnts_iqp"):
        read_waypoints_file(f)
    f.write_text("{not json")
    with pytest.raises(BadTrack, match="not valid JSON"):
        read_waypoints_file(f)


def test_import_then_load(tmp_path, monkeypatch, oval):
    monkeypatch.setenv("RXR_HOME", str(tmp_path))
    out, why = import_track(oval.source, "my_oval")
    assert out.is_file()
    t = load_track("my_oval")
    assert t.length == pytest.approx(oval.length)
    # no speed_scaling.yaml beside the oval: the race stack's default, said out loud
    assert t.speed_scaling == 0.5 and "race stack's default 0.5" in why


RACE_STACK_SCALING = """global_limit: 0.5
n_sectors: {n}
Sector0:
  start: 0
  end: 40
  scaling: 0.5
  only_FTG: false
  no_FTG: false
"""


def test_import_of_a_race_stack_map_folder_keeps_its_speed_scaling(tmp_path, monkeypatch, oval):
    """A map folder as the race stack lays it out (JFR_racingv5: global_limit 0.5, one sector at 0.5)."""
    import shutil

    monkeypatch.setenv("RXR_HOME", str(tmp_path / "home"))
    folder = tmp_path / "stack_master" / "maps" / "JFR_racingv5"
    folder.mkdir(parents=True)
    shutil.copy(oval.source, folder / "global_waypoints.json")
    (folder / "speed_scaling.yaml").write_text(RACE_STACK_SCALING.format(n=1))
    _, why = import_track(folder / "global_waypoints.json", "jfr")
    assert load_track("jfr").speed_scaling == 0.5 and "sector scaling 0.5" in why
    assert load_track("jfr").vref_at(0.0) == pytest.approx(0.5 * load_track("jfr").vx_at(0.0))
    # sectors that differ: the lowest, and the message says so
    (folder / "speed_scaling.yaml").write_text(RACE_STACK_SCALING.format(n=2) + "Sector1:\n  start: 41\n  end: 80\n"
                                               "  scaling: 0.8\n")
    _, why = import_track(folder / "global_waypoints.json", "jfr2")
    assert load_track("jfr2").speed_scaling == 0.5 and "lowest" in why and "0.5, 0.8" in why
    # a file given on the command line wins over the one beside the map
    given = tmp_path / "mine.yaml"
    given.write_text("speed_scaling: 0.7\n")
    import_track(folder / "global_waypoints.json", "jfr3", scaling_file=given)
    assert load_track("jfr3").speed_scaling == 0.7
    # the race stack clips every sector to its global_limit
    (folder / "speed_scaling.yaml").write_text("global_limit: 0.5\nn_sectors: 1\nSector0: {start: 0, end: 40, scaling: 0.8}\n")
    _, why = import_track(folder / "global_waypoints.json", "jfr4")
    assert load_track("jfr4").speed_scaling == 0.5 and "global_limit" in why
    # an unreadable file beside the map: an error, unless --speed-scaling gives another
    (folder / "speed_scaling.yaml").write_text("Sector0: {start: 0}\n")
    with pytest.raises(BadTrack, match="scaling"):
        import_track(folder / "global_waypoints.json", "bad")
    import_track(folder / "global_waypoints.json", "jfr5", scaling_file=given)
    assert load_track("jfr5").speed_scaling == 0.7


def test_the_default_car_laps_an_imported_map_at_its_scaling(tmp_path, monkeypatch, oval):
    from robotxr1_cli.env.rollout import Roller, RolloutConfig

    monkeypatch.setenv("RXR_HOME", str(tmp_path))
    import_track(oval.source, "imported")
    res = Roller(RolloutConfig(track="imported", protocol="paper")).run({})
    assert res.contacts == 0 and res.laps >= 2.0


def test_track_path_env(tmp_path, monkeypatch, oval):
    import shutil

    (tmp_path / "elsewhere").mkdir()
    shutil.copy(oval.source, tmp_path / "elsewhere" / "global_waypoints.json")
    monkeypatch.setenv("RXR_TRACK_PATH", str(tmp_path))
    assert load_track("elsewhere").length == pytest.approx(oval.length)


def test_generated_oval_raceline_is_inside_and_shorter(oval):
    from robotxr1_cli.env.trackgen import OvalSpec, generate_oval
    from robotxr1_cli.env.tracks import Track

    data = generate_oval(OvalSpec(straight=5, radius=2.5, width=2.4))
    t = Track.from_waypoints("g", data["global_traj_wpnts_iqp"]["wpnts"], data["centerline_waypoints"]["wpnts"])
    assert t.length < t.centerline_length  # the raceline cuts the corners
    assert (t.d_left >= 0.35 - 1e-3).all() and (t.d_right >= 0.35 - 1e-3).all()  # the margin holds
    # the speed profile respects the lateral-acceleration limit
    wp = data["global_traj_wpnts_iqp"]["wpnts"]
    assert max(w["vx_mps"] ** 2 * abs(w["kappa_radpm"]) for w in wp) <= 7.0 + 1e-6
    assert max(w["vx_mps"] for w in wp) <= 8.0 + 1e-9
    assert oval.length == pytest.approx(31.76, abs=0.05)  # the shipped oval is what the generator makes


def test_speed_scaling_sits_beside_the_waypoints(tmp_path, grand_tour, circle, oval):
    from robotxr1_cli.env.tracks import read_waypoints_file

    assert (grand_tour.speed_scaling, circle.speed_scaling, oval.speed_scaling) == (0.75, 0.7, 1.0)
    s = np.linspace(0, grand_tour.length, 50)
    assert np.allclose(grand_tour.vref_at(s), 0.75 * grand_tour.vx_at(s))
    d = tmp_path / "t"
    d.mkdir()
    (d / "global_waypoints.json").write_text(Path(oval.source).read_text())
    (d / "speed_scaling.yaml").write_text("speed_scaling: fast\n")
    with pytest.raises(BadTrack, match="speed_scaling"):
        read_waypoints_file(d / "global_waypoints.json")


# ----- generated track families -------------------------------------------------------------------------------


def test_a_filleted_square_has_the_length_of_its_straights_and_arcs():
    from robotxr1_cli.env.families import STEP, filleted_centerline

    side, r = 10.0, 2.0
    sq = np.array([[0, 0], [side, 0], [side, side], [0, side]], float)
    c = filleted_centerline(sq, np.full(4, r))
    assert len(c) * STEP == pytest.approx(4 * (side - 2 * r) + 2 * np.pi * r, abs=0.05)
    dist = np.linalg.norm(c - [side / 2, side / 2], axis=1)  # from the square's middle
    assert dist.min() == pytest.approx(side / 2, abs=1e-2)  # the middles of the edges
    assert dist.max() == pytest.approx((side / 2 - r) * np.sqrt(2) + r, abs=1e-2)  # the middles of the arcs
    assert filleted_centerline(sq, np.full(4, 5.0)) is None  # two 5 m fillets do not fit on a 10 m edge


def test_family_tracks_are_deterministic_distinct_and_valid():
    from robotxr1_cli.env.families import FAMILIES, STEP, generate, walls_clear

    for fam, spec in FAMILIES.items():
        a, b = generate(fam, 0), generate(fam, 0)
        assert a == b  # a (family, index) pair is one track everywhere
        c = generate(fam, 1)
        assert c["centerline_waypoints"] != a["centerline_waypoints"]
        for d in (a, c):
            cl = d["centerline_waypoints"]["wpnts"]
            xy = np.array([[w["x_m"], w["y_m"]] for w in cl])
            width = cl[0]["d_left"] + cl[0]["d_right"]
            assert spec.width[0] <= width <= spec.width[1]
            assert spec.length[0] <= len(xy) * STEP <= spec.length[1]
            gaps = np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1)
            assert gaps.max() < 1.5 * STEP  # closed and evenly spaced, the last point next to the first
            assert walls_clear(xy, width, spec.clearance)
            race = d["global_traj_wpnts_iqp"]["wpnts"]
            assert min(min(w["d_left"], w["d_right"]) for w in race) >= 0.35 - 1e-6  # the raceline keeps its margin
            assert max(abs(w["kappa_radpm"]) for w in race) < 1.0 / (width / 2 + 0.3)  # the inner wall keeps a radius


def test_family_specs_expand_and_bad_ones_say_why():
    from robotxr1_cli.env.families import expand, parse_name
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.train.config import track_list

    assert expand("family:mixed:3:5") == ("mixed-5", "mixed-6", "mixed-7")
    assert track_list("circle, family:hairpins:2") == ("circle", "hairpins-0", "hairpins-1")
    assert parse_name("chicanes-12") == ("chicanes", 12) and parse_name("grand_tour") is None
    for bad in ("family:mixed", "family:mixed:0", "family:mixed:x", "family:nope:2", "family:mixed:2:1:1"):
        with pytest.raises(BadConfig):
            expand(bad)


def test_a_family_is_written_on_first_use_and_punishes_what_the_grand_tour_punishes(tmp_path, monkeypatch):
    from robotxr1_cli.env.pool import rollout_many
    from robotxr1_cli.env.rollout import RolloutConfig
    from robotxr1_cli.train.config import GRPOMPCConfig

    monkeypatch.setenv("RXR_HOME", str(tmp_path))
    cfg = GRPOMPCConfig(track="family:hairpins:1,family:chicanes:1")
    cfg.check()  # writes them
    assert (tmp_path / "tracks" / "hairpins-0" / "global_waypoints.json").is_file()
    assert load_track("chicanes-0").length > 25
    # the default drives them; an answer that drops the lateral weights (it hits the Grand Tour's walls) does not
    res = rollout_many(RolloutConfig(track="hairpins-0"), [({}, None, "hairpins-0"), ({}, None, "chicanes-0"),
                                                            ({"qn": 0, "qalpha": 0, "v_min": 5}, None, "hairpins-0")])
    assert [r.crashed for r in res] == [False, False, True]


def test_a_family_track_an_older_generator_wrote_is_drawn_again(tmp_path, monkeypatch):
    from robotxr1_cli.env.families import ensure, write_family

    monkeypatch.setenv("RXR_HOME", str(tmp_path))
    (f,) = write_family("sweepers", 1)
    good = f.read_text()
    assert ensure(["sweepers-0"]) == []  # current: left alone
    stale = json.loads(good)
    stale["map_info_str"]["data"] = stale["map_info_str"]["data"].replace("rxr family v1", "rxr family v0")
    f.write_text(json.dumps(stale))
    assert ensure(["sweepers-0"]) == [f] and f.read_text() == good
