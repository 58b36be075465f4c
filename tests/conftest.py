"""Shared fixtures: the paper scenario, a seeded rng, a tracker after one update."""

from __future__ import annotations

import numpy as np
import pytest

from muav_core import config, world
from muav_core.planners import Team
from muav_core.tracker import Tracker


@pytest.fixture
def paper() -> config.Scenario:
    return config.paper_scenario()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def paper_team() -> Team:
    return Team(
        receiver_ids=(1, 2),
        pos_m=np.array([[1500.0, 50.0], [-2000.0, -2000.0]]),
        heading_rad=np.zeros(2),
        airspeed_mps=np.full(2, 10.0),
        prev_cmd_rad=np.zeros(2),
    )


@pytest.fixture
def paper_tracker(paper: config.Scenario) -> Tracker:
    """The paper scenario's tracker after its first measurement update."""
    tr = Tracker.from_scenario(paper, 0)
    truth = world.make_truth(paper, 0)
    meas = [
        world.synthesize(paper, 0, truth, 0.0, 1, 1500.0, 50.0, 10.0, 0.0),
        world.synthesize(paper, 0, truth, 0.0, 2, -2000.0, -2000.0, 10.0, 0.0),
    ]
    tr.update(meas)
    return tr
