"""What a companion knows of its peers, and the safety policy for stale data.

Pure: times are the companion's own autopilot clock. A sample's time is its
stamp where the clocks can be compared: both in UNIX time (the shared base,
:mod:`companion.peers.clock`), mapped into own autopilot time with the own
clock's offset; else (a peer on its autopilot time, payload version 1, or no
UNIX time here yet) the time it arrived. Never later than its arrival.
Policy, per peer:

- **fresh** (last sample younger than ``stale_after_s``): avoided at its
  reported p_o, carried along its reported velocity for the time since the
  sample was taken, with the mission's sphere radius d;
- **stale** (no sample for longer): still avoided where that carries it at
  ``stale_after_s``, with the radius grown by ``speed_bound`` times the time
  beyond (as far as it could have moved);
- **lost** (no sample for ``lost_after_s``): dropped from the avoidance. A
  token that goes (the process left or crashed) is logged at once, but the
  last position is still avoided, growing, until then: a vehicle whose
  companion died is still in the air, held and then landed by its
  autopilot's own failsafe where it was.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from companion.peers.clock import AUTOPILOT, UNIX, UnixClock
from companion.peers.codec import PayloadError, PeerState, decode


def shares_state_at(time_s: float, control_rate_hz: float, share_rate_hz: float | None) -> bool:
    """Whether the control step at autopilot time ``time_s`` publishes its state: the
    first step in each share period (every step when ``share_rate_hz`` is None). A
    function of the time alone, so companions on one clock agree (lockstep)."""
    if share_rate_hz is None:
        return True
    t_us = int(round(time_s * 1e6))
    period_us = int(round(1e6 / share_rate_hz))
    return t_us // period_us != (t_us - int(round(1e6 / control_rate_hz))) // period_us


class AgeHistogram:
    """Peer-data ages (s) in bins of ``resolution_s`` over [``low_s``, ``high_s``), ages
    outside in the end bins: constant memory however long a real-time flight lasts.
    Autopilot stamps are whole milliseconds, so 1 ms bins keep the ages exactly."""

    def __init__(self, resolution_s: float = 1e-3, low_s: float = -1.0, high_s: float = 10.0):
        self.resolution_s, self.low_s = resolution_s, low_s
        self.counts = np.zeros(int(round((high_s - low_s) / resolution_s)), np.int64)
        self.count = 0
        self.max_s = -np.inf

    def add(self, age_s: float) -> None:
        i = int(round((age_s - self.low_s) / self.resolution_s))
        self.counts[min(max(i, 0), len(self.counts) - 1)] += 1
        self.count += 1
        self.max_s = max(self.max_s, age_s)

    def percentile(self, q: float) -> float | None:
        """The smallest binned age with at least q % of the ages at or below it."""
        if not self.count:
            return None
        i = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.count))
        return self.low_s + i * self.resolution_s


@dataclass
class PeerRecord:
    state: PeerState
    received_at: float  # own autopilot time of the sample (its stamp mapped, or its arrival), s
    alive: bool = True


@dataclass
class PeerTable:
    own_id: str
    stale_after_s: float = 0.5
    lost_after_s: float = 3.0
    speed_bound: float = 3.5  # m/s, how fast a peer may move while unheard
    clock: UnixClock | None = None  # own autopilot -> UNIX time, once SYSTEM_TIME gave it
    peers: dict[str, PeerRecord] = field(default_factory=dict)
    alive: set = field(default_factory=set)
    dropped: dict[str, int] = field(default_factory=dict)
    events: list = field(default_factory=list)  # (kind, peer id) for the log
    _status: dict = field(default_factory=dict)  # last status reported per peer
    _unix_now: tuple = (None, None, None, 0)  # (now, clock intercept, slope): its UNIX µs, memoised

    def note_dropped(self, reason: str) -> None:
        """Count a sample dropped for ``reason`` (the report's ``dropped``)."""
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def on_token(self, peer_id: str, present: bool) -> None:
        if peer_id == self.own_id:
            return
        if present and peer_id not in self.alive:
            self.alive.add(peer_id)
            self.events.append(("appeared", peer_id))
        elif not present and peer_id in self.alive:
            self.alive.discard(peer_id)
            self.events.append(("token lost", peer_id))
            if peer_id in self.peers:
                self.peers[peer_id].alive = False

    def on_payload(self, key_id: str, payload: bytes, now: float, decoder=decode) -> PeerState | None:
        """A sample from the key ``.../vehicles/<key_id>/state``; None if dropped.
        ``decoder``: :func:`companion.peers.codec.decode`, or a process's shared one."""
        if key_id == self.own_id:
            return None
        try:
            state = decoder(payload, key_id)
        except PayloadError as exc:
            self.note_dropped(exc.reason)
            return None
        rec = self.peers.get(key_id)
        if rec is not None and state.time_us < rec.state.time_us:
            self.note_dropped("out_of_order")
            return None
        self.peers[key_id] = PeerRecord(state, self.sample_time(state, now), alive=True)
        return state

    def sample_time(self, state: PeerState, now: float) -> float:
        """Own autopilot time (s) of a sample arriving at ``now``: its UNIX stamp mapped
        with own clock's offset, never later than ``now``; its arrival where the clocks
        cannot be compared. Exactly ``now`` when it is this very instant's (lockstep)."""
        clock = self.clock
        if state.time_base != UNIX or clock is None or not clock.known:
            return now
        lag_us = self._unix_us_of(now) - state.time_us
        return now if lag_us <= 0 else now - lag_us * 1e-6

    def _unix_us_of(self, now: float) -> int:
        """``clock.to_unix_us`` of own time ``now`` (s), once per instant and clock fit:
        every peer's sample of one step is mapped with the same figure."""
        clock = self.clock
        n, intercept, slope, unix_us = self._unix_now
        if n != now or intercept != clock.intercept or slope != clock.slope:
            unix_us = clock.to_unix_us(int(round(now * 1e6)))
            self._unix_now = (now, clock.intercept, clock.slope, unix_us)
        return unix_us

    def avoidance_set(self, now: float, d: float):
        """(positions (k, 3), radii (k,), ids, velocities (k, 3)) of the peers to avoid now."""
        recs = [(pid, rec) for pid, rec in sorted(self.peers.items())
                if now - rec.received_at <= self.lost_after_s]  # older: lost for good
        if not recs:
            return np.zeros((0, 3)), np.zeros(0), [], np.zeros((0, 3))
        age = now - np.array([rec.received_at for _, rec in recs], float)
        vel = np.array([rec.state.velocity for _, rec in recs], float)
        carried = np.maximum(0.0, np.minimum(age, self.stale_after_s))  # dead reckoning up to stale
        pos = np.array([rec.state.position for _, rec in recs], float) + carried[:, None] * vel
        rad = d + self.speed_bound * np.maximum(0.0, age - self.stale_after_s)
        return pos, rad, [pid for pid, _ in recs], vel

    def status(self, peer_id: str, now: float) -> str:
        rec = self.peers.get(peer_id)
        if rec is None:
            return "unknown"
        return self._status_at(now - rec.received_at)

    def _status_at(self, age: float) -> str:
        if age > self.lost_after_s:
            return "lost"
        return "fresh" if age <= self.stale_after_s else "stale"

    def note_status_changes(self, now: float) -> None:
        """Log (in ``events``) each peer's change between fresh, stale and lost."""
        last, changed = self._status, []
        for pid, rec in self.peers.items():  # unsorted: only the changes are sorted
            status = self._status_at(now - rec.received_at)
            if last.get(pid, "fresh") != status:
                changed.append((pid, status))
            last[pid] = status
        self.events.extend((status, pid) for pid, status in sorted(changed))

    def missing_states(self, time_us: int, ids) -> list[str]:
        """Those of ``ids`` with no sample of own autopilot time ``time_us`` or later yet
        (lockstep: one clock, so a peer's autopilot stamp is comparable too)."""
        behind = self._behind(time_us)
        return sorted(pid for pid in ids if pid not in self.peers or behind(self.peers[pid]))

    def missing_count(self, time_us: int, ids) -> int:
        """``len(missing_states(time_us, ids))``, unsorted: a lockstep wait asks it often."""
        behind, peers = self._behind(time_us), self.peers
        return sum(1 for pid in ids if pid not in peers or behind(peers[pid]))

    def _behind(self, time_us: int):
        """Whether a record has no sample of own autopilot time ``time_us`` or later."""
        clock = self.clock
        unix_us = clock.to_unix_us(time_us) if clock is not None and clock.known else None

        def behind(rec: PeerRecord) -> bool:
            st = rec.state
            if st.time_base == AUTOPILOT:
                return st.time_us < time_us
            if unix_us is not None:
                return st.time_us < unix_us
            return rec.received_at < time_us * 1e-6 - 5e-7  # arrival, to the microsecond
        return behind
