"""Link impairments in one place: the delay line that both the UDP proxy
(:mod:`sitl.testing.link_proxy`, wall time) and the SITL's faulty link (autopilot
time) hold frames in, and :class:`FaultyLink`, which wraps the SITL's transport with
the mission's ``link_blackout``, ``packet_loss`` and ``latency`` faults.

A lost frame excuses its vehicle from this tick's lockstep wait (explicitly, through
the gate); a delayed setpoint counts as answered when it arrives, and acts later.
"""

from __future__ import annotations

import heapq

LINK_FAULT_TYPES = ("link_blackout", "packet_loss", "latency")
TX, RX, URGENT = 0, 1, 2  # the directions of a frame, for its packet-loss stream


def frame_msgid(frame: bytes) -> int:
    """The message id of a packed MAVLink 2 (0xFD) or 1 (0xFE) frame; -1 if neither."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return -1


class DelayLine:
    """Items released at a time of some clock, in order (ties: first in, first out)."""

    def __init__(self, tolerance: float = 0.0):
        self._heap: list = []
        self._seq = 0
        self._tolerance = tolerance

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, release: float, item) -> None:
        self._seq += 1
        heapq.heappush(self._heap, (release, self._seq, item))

    def next_release(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def due(self, now: float):
        """Pop and yield every item whose time has come."""
        while self._heap and self._heap[0][0] <= now + self._tolerance:
            yield heapq.heappop(self._heap)[2]


def has_link_faults(mission) -> bool:
    return any(f.type in LINK_FAULT_TYPES for f in mission.spec.faults)


class FaultyLink:
    """The SITL's link under the mission's link faults (a :class:`FaultSchedule`);
    ``now()`` is autopilot time, ``mission_now()`` the faults' clock."""

    def __init__(self, schedule, n: int, now, mission_now, gate):
        self.schedule = schedule
        self.now, self.mission_now, self.gate = now, mission_now, gate
        self._out = [DelayLine(1e-9) for _ in range(n)]  # (frame, stamp)
        self._in = [DelayLine(1e-9) for _ in range(n)]  # messages

    def _lost(self, ep, counter: str, stream: tuple) -> bool:
        if not self.schedule.link_down(self.mission_now(), ep.index, stream):
            return False
        setattr(ep.counters, counter, getattr(ep.counters, counter) + 1)
        self.gate.excuse(ep.index)
        return True

    def send(self, transport, ep, frame: bytes, stamp) -> None:
        if self._lost(ep, "tx_lost_fault", (TX, frame_msgid(frame))):
            return
        delay = self.schedule.delay(self.mission_now(), ep.index)
        if delay > 0:  # sent at the first tick after t + delay
            self._out[ep.index].push(self.now() + delay, (frame, stamp))
        else:
            transport.transmit(ep, frame, stamp)

    def receive(self, transport, ep, addr, msgs: list) -> None:
        if self._lost(ep, "rx_lost_fault", (RX, msgs[0].get_msgId() if msgs else -1)):
            return
        good = transport.accept(ep, addr, msgs)
        delay = self.schedule.delay(self.mission_now(), ep.index)
        for msg in msgs:
            if delay > 0 and msg in good:  # it arrived; it acts later
                if msg.get_type() == "SET_ATTITUDE_TARGET":
                    self.gate.answered(ep.index, int(msg.time_boot_ms))
                self._in[ep.index].push(self.now() + delay, msg)
            else:
                transport.deliver(ep, msg)

    def send_now_allowed(self, ep) -> bool:
        return not self.schedule.link_down(self.mission_now(), ep.index, (URGENT,))

    def release(self, transport) -> None:
        t = self.now()
        for ep in transport.endpoints:
            for frame, stamp in self._out[ep.index].due(t):
                transport.transmit(ep, frame, stamp)
            for msg in self._in[ep.index].due(t):
                transport.deliver(ep, msg)
