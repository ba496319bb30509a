"""The companion's side of peer sharing at each control step: publish its p_o,
take in its peers' (waiting for the states of the same step in lockstep), and
give the control step its peers snapshot.

Over any peer source with the :class:`companion.peers.zenoh_link.ZenohPeers`
interface (``table``, ``publish``, ``pump``, ``wait``, ``published``, ``close``),
for instance one wrapped by :mod:`sitl.hosting.partition`.
"""

from __future__ import annotations

import logging

import numpy as np

from companion.core.step import Surroundings
from companion.lib.frames import quat_to_rotation
from companion.lib.logs import LimitFilter
from companion.lib.model import displaced_point, displaced_point_velocity
from companion.lib.state import VehicleState
from companion.lib.swarm_status import GOING, READY
from companion.peers.clock import AUTOPILOT, BASE_NAMES, UNIX, UnixClock
from companion.peers.table import AgeHistogram, shares_state_at
from companion.peers.zenoh_link import apply_sample

log = logging.getLogger(__name__)
log.addFilter(LimitFilter())


class PeerExchange:
    """``lockstep``: the autopilot's clock is shared (the bundled SITL in lockstep), so
    peers publish at the same steps; ``wait_in_lockstep``: wait for their states of
    this very step (off where a fault may keep a state from ever coming)."""

    def __init__(self, source, expected_peers, delta_m: float, control_rate_hz: float,
                 share_rate_hz: float | None = None, lockstep: bool = False,
                 wait_in_lockstep: bool = True, lockstep_timeout_s: float = 2.0):
        self.source = source
        self.table = source.table
        self.expected = set(expected_peers)
        self.delta = delta_m
        self.control_rate = control_rate_hz
        self.share_rate = share_rate_hz  # None: every control step
        self.lockstep = lockstep
        self.wait_in_lockstep = wait_in_lockstep
        self.timeout_s = lockstep_timeout_s
        self.wait_timeouts = 0
        self.ages = AgeHistogram()  # real time: own time - the time of the peer's data used
        if self.table.clock is None:  # fed SYSTEM_TIME by the companion (on_system_time)
            self.table.clock = UnixClock()
        self.clock = self.table.clock
        self.time_base = None  # the base of own stamps, once the first is published
        self.governor = None  # companion.runtime.overload.Governor in real time: sheds peer work first
        self._last_share_t = -1e9  # autopilot time of the last share (real time)

    def on_system_time(self, time_unix_usec: int, time_boot_ms: int) -> None:
        """The autopilot's SYSTEM_TIME: learn UNIX minus autopilot time."""
        self.clock.feed(time_unix_usec, time_boot_ms)

    def _stamp(self, time_us: int) -> tuple:
        """Own stamp of autopilot time ``time_us``: UNIX time once known, else autopilot time."""
        clock = self.clock
        stamp = (clock.to_unix_us(time_us), UNIX) if clock.known else (time_us, AUTOPILOT)
        if stamp[1] != self.time_base:
            self.time_base = stamp[1]
            if stamp[1] == UNIX:
                log.info("peer time base: UNIX time from SYSTEM_TIME (%s)", clock.describe())
            else:
                log.info("peer time base: autopilot time until SYSTEM_TIME gives a UNIX time (peer "
                         "data ages taken from arrival; exact only where all autopilots share one clock)")
        return stamp

    def await_alive(self, timeout_s: float) -> list:
        """Lockstep, before the first step: wait at most ``timeout_s`` wall seconds until every
        expected peer's liveliness token is seen (the Zenoh mesh is up), so that no step's
        exchange waits on a session still connecting; the peers still absent (sorted)."""
        if self.expected - self.table.alive:
            log.info("lockstep: waiting up to %g s for peers %s on Zenoh before the autopilot", timeout_s,
                     ", ".join(sorted(self.expected - self.table.alive)))
            self.source.wait(lambda: len(self.expected - self.table.alive), 0.0, timeout_s)
        return sorted(self.expected - self.table.alive)

    def missing(self) -> tuple:
        """The mission's peers not heard from yet, or heard but not ready to fly (sorted):
        the start barrier waits for them (their status, :mod:`companion.peers.codec`)."""
        peers = self.table.peers
        return tuple(sorted(p for p in self.expected if p not in self.table.alive or p not in peers
                            or peers[p].state.status not in GOING))

    def exchange(self, s: VehicleState, in_control: bool, status: int = READY) -> None:
        """Publish this sample's p_o (at share steps), with this companion's ``status``, and
        take in the peers' states."""
        table = self.table
        time_us = int(round(s.time_s * 1e6))
        g = self.governor
        if g is None:  # no governor (lockstep): by the clock's periods, peers share at the same steps
            share = shares_state_at(s.time_s, self.control_rate, self.share_rate)
        else:  # real time: once a share period (longer when overloaded) has passed since the last,
            # whatever the stream's rate (a period boundary between two slow samples is not missed)
            base, since = 1.0 / (self.share_rate or self.control_rate), s.time_s - self._last_share_t
            share = since >= g.share_every * base - 0.5 / self.control_rate
            g.shares_skipped += not share and since >= base - 0.5 / self.control_rate
        if share:
            self._last_share_t = s.time_s
            R = quat_to_rotation(s.attitude)
            self.source.publish(time_us, displaced_point(self.delta, s.position, R),
                                displaced_point_velocity(self.delta, R, s.velocity_body, s.rates),
                                self._stamp(time_us), status)
        if self.lockstep and not share:  # peers publish at the same steps: nothing to wait for
            self.source.pump(s.time_s)
        elif self.lockstep and self.wait_in_lockstep:  # use the peers' states of this same step
            if not self.source.wait(lambda: table.missing_count(time_us, table.alive), s.time_s,
                                    self.timeout_s):
                self.wait_timeouts += 1
                log.warning("lockstep: no state of %s for t=%.3f s within %g s wall (count %d)",
                            table.missing_states(time_us, table.alive), s.time_s, self.timeout_s,
                            self.wait_timeouts, extra={"decades": "lockstep timeout"})
        else:  # real time: the freshest state; its age (in the shared base, else since arrival)
            self._intake(s.time_s)
            if in_control:  # the ages of the data the control uses
                for rec in table.peers.values():
                    self.ages.add(s.time_s - rec.received_at)
        table.note_status_changes(s.time_s)
        for kind, pid in table.events:
            log.info("peer %s: %s", pid, kind)
        table.events.clear()

    def _intake(self, now: float) -> None:
        """The queued peer samples; overloaded, only each peer's newest state (and every token)."""
        g = self.governor
        if g is None or not g.coalesce or not hasattr(self.source, "take"):
            self.source.pump(now)
            return
        items = list(self.source.take())
        newest = {item[1]: i for i, item in enumerate(items) if item[0] == "state"}
        for i, item in enumerate(items):
            if item[0] == "state" and newest[item[1]] != i:
                g.coalesced += 1
            else:
                apply_sample(self.table, item, now)

    def surroundings(self, now: float, obstacles: np.ndarray, d: float) -> Surroundings:
        """The obstacles, then the peers to avoid now (stale ones with a growing radius)."""
        pos, rad, _, vel = self.table.avoidance_set(now, d)
        if not len(obstacles):
            return Surroundings(pos, vel, rad)
        return Surroundings(np.vstack([obstacles, pos]), np.vstack([np.zeros_like(obstacles), vel]),
                            np.concatenate([np.full(len(obstacles), d), rad]))

    def report(self) -> dict:
        ages = self.ages
        return {"dropped": dict(self.table.dropped), "lockstep_timeouts": self.wait_timeouts,
                "published": self.source.published, "seen": sorted(self.table.peers),
                "age_p50_s": ages.percentile(50), "age_p99_s": ages.percentile(99),
                "age_max_s": float(ages.max_s) if ages.count else None,
                "time_base": None if self.time_base is None else BASE_NAMES[self.time_base],
                "clock": {"samples": self.clock.samples, "ignored": self.clock.ignored,
                          "jumps": self.clock.jumps, "drift_ppm": self.clock.slope * 1e6}}

    def log_summary(self) -> None:
        log.info("peer payloads dropped: %s; lockstep waits timed out: %d",
                 self.table.dropped or "none", self.wait_timeouts)
        if self.ages.count:
            log.info("peer data age: p50 %.1f ms, p99 %.1f ms, max %.1f ms", self.ages.percentile(50) * 1e3,
                     self.ages.percentile(99) * 1e3, self.ages.max_s * 1e3)

    def close(self) -> None:
        self.source.close()
