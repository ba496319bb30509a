"""The state-stream watchdog: a lost SET_MESSAGE_INTERVAL must not leave the
companion at an autopilot's default rate (10 Hz)."""

from __future__ import annotations

from collections import deque

CHECK_EVERY_S = 1.0  # of autopilot time
SLOW_FRACTION = 0.7


class StreamWatchdog:
    """Fed every state sample's time; says when the stream is slower than asked."""

    def __init__(self, control_rate_hz: float, window: int = 50):
        self.control_rate = control_rate_hz
        self._stamps: deque = deque(maxlen=window)
        self._checked = -1.0

    def slow_rate(self, t: float) -> float | None:
        """Once per CHECK_EVERY_S: the measured rate if below SLOW_FRACTION of the control rate."""
        stamps = self._stamps
        stamps.append(t)
        if t - self._checked < CHECK_EVERY_S or len(stamps) < 5:
            return None
        self._checked = t
        rate = (len(stamps) - 1) / max(stamps[-1] - stamps[0], 1e-9)
        return rate if rate < SLOW_FRACTION * self.control_rate else None
