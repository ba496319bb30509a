"""Wall-clock instants of each tick's telemetry, of each vehicle's state sent and of its answer
(the bench attaches one to a server as ``server.timing``)."""

from __future__ import annotations


class TickTiming:
    def __init__(self, n: int):
        self.tick_wall: dict[int, float] = {}  # time_boot_ms -> wall time the state went out
        self.latency: list[list[float]] = [[] for _ in range(n)]  # state out -> setpoint in, s
        self.arrivals: list[list[float]] = [[] for _ in range(n)]  # setpoint arrival wall times
        self.stamps: list[list[int]] = [[] for _ in range(n)]  # the time_boot_ms each answers
        self.sent: list[dict[int, float]] = [{} for _ in range(n)]  # time_boot_ms -> wall its state went
        self.recording = True

    def on_tick(self, stamp_ms: int, wall: float) -> None:
        if self.recording:
            self.tick_wall[stamp_ms] = wall

    def on_sent(self, i: int, stamp_ms: int, wall: float) -> None:
        """Vehicle i's state of ``stamp_ms`` went out (at its own phase in real time)."""
        if self.recording:
            self.sent[i][stamp_ms] = wall

    def on_answer(self, i: int, stamp_ms: int, wall: float) -> None:
        sent = self.sent[i].get(stamp_ms, self.tick_wall.get(stamp_ms))
        if self.recording and sent is not None:
            self.latency[i].append(wall - sent)
            self.arrivals[i].append(wall)
            self.stamps[i].append(stamp_ms)
