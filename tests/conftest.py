from pathlib import Path

import pytest

SHARED_TRACKS = Path(__file__).resolve().parents[2] / "shared" / "data" / "tracks"


def _need_shared():
    if not (SHARED_TRACKS / "grand_tour" / "global_waypoints.json").is_file():
        pytest.skip("needs ../shared/data/tracks (the race stack's tracks) beside the repository")


@pytest.fixture(scope="session")
def grand_tour():
    _need_shared()
    from robotxr1_cli.tracks import load_track

    return load_track("grand_tour")


@pytest.fixture(scope="session")
def circle():
    _need_shared()
    from robotxr1_cli.tracks import load_track

    return load_track("circle")


@pytest.fixture(scope="session")
def oval():
    from robotxr1_cli.tracks import load_track

    return load_track("oval")


@pytest.fixture(scope="session")
def gt_roller(grand_tour):
    from robotxr1_cli.rollout import Roller, RolloutConfig

    return Roller(RolloutConfig(track="grand_tour"), track=grand_tour)
