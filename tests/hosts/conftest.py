"""Tests with real network hops: hosts made of network namespaces (:mod:`hosts_netns`).
Every test here is marked ``hosts``, ``process`` and ``slow``; each skips, saying why,
where namespaces cannot be made (not root, no ``ip``)."""

from pathlib import Path

import pytest
from hosts_netns import Network, cannot_make_namespaces

MISSIONS = Path(__file__).resolve().parents[2] / "mission_configs"


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).resolve().parent
    for item in items:
        if here in Path(str(item.fspath)).resolve().parents:
            for marker in ("hosts", "process", "slow"):
                item.add_marker(marker)
            if "flies" in item.name or "mid_flight" in item.name:
                if not config.getoption("--hosts-flights"):
                    item.add_marker(pytest.mark.skip(reason=FLIGHTS_OPT_IN))


# The real-time flights judge figures (pairs, ages, recovery) on a 2-core host shared with
# their own nine processes. The router flight's peer-age p99 of 0.5-0.7 s seen before was not
# the network (stamp to arrival p99 <= 20 ms, the clock fit within 1 ms, the SITLs' lag <= 0.2 s):
# the start barrier let the others engage a settle period (up to 1 s) before the last one, so
# their missions ended that much earlier and the last flew on among their ageing states
# (companion/core/phase_types.py: ready only once settled).
FLIGHTS_OPT_IN = ("real-time flights across the namespace hosts are opt-in: --hosts-flights "
                  "(they need the host's cores to themselves)")


@pytest.fixture
def network():
    """A :class:`Network` to add hosts and links to; all of it is removed afterwards."""
    reason = cannot_make_namespaces()
    if reason is not None:
        pytest.skip(reason)
    net = Network()
    try:
        yield net
    finally:
        net.close()
