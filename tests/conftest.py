"""Shared fixtures: the airframe and controller model of the paper missions."""

from pathlib import Path

import numpy as np
import pytest

from companion.control.saturated import ControllerModel
from companion.mission import load_airframe

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "mission_configs"


@pytest.fixture
def airframe():
    return load_airframe("hummingbird")


@pytest.fixture
def model(airframe):
    return ControllerModel(mass=airframe.mass, inertia=airframe.inertia, damping=airframe.damping,
                           delta=-0.1, kp=2.0, kd=np.array([2.5, 2.5, 2.5]))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
