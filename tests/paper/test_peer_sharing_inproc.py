"""zenoh.share_rate_hz in the in-process reference: peers seen at the steps that share."""

import numpy as np
import yaml
from conftest import MISSIONS

from sitl.mission import parse_mission
from sitl.runner.inproc import run_inproc


def reconfiguration(seconds, share_rate_hz=None):
    d = yaml.safe_load((MISSIONS / "paper_reconfiguration.yaml").read_text())
    d["duration_s"] = seconds
    if share_rate_hz is not None:
        d.setdefault("zenoh", {})["share_rate_hz"] = share_rate_hz
    return run_inproc(parse_mission(d)).series


def default_rate(reconfiguration_inproc, like):
    """The first ticks of the session's 150 s run at the default rate, as many as ``like`` has
    (a shorter run of the same mission is the same flight, tick for tick)."""
    _, full, _ = reconfiguration_inproc
    return {k: v[:len(like["p_o"])] for k, v in full.series.items()}


def test_sharing_every_control_step_is_the_default(reconfiguration_inproc):
    b = reconfiguration(20.0, share_rate_hz=100.0)
    a = default_rate(reconfiguration_inproc, b)
    assert np.array_equal(a["p_o"], b["p_o"])


def test_a_lower_share_rate_changes_the_flight_a_little(reconfiguration_inproc):
    b = reconfiguration(40.0, share_rate_hz=25.0)
    a = default_rate(reconfiguration_inproc, b)
    gap = np.linalg.norm(a["p_o"] - b["p_o"], axis=-1)
    assert gap.max() > 1e-6  # the peers really are held between shares
    assert gap.max() < 0.5, gap.max()
