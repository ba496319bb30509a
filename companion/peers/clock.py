"""The time base peers share: UNIX time, learnt from the autopilot's SYSTEM_TIME.

Each autopilot counts its own time since boot; two vehicles booted 10 s apart
disagree by 10 s, and their crystals drift apart by tens of ppm. SYSTEM_TIME
pairs the autopilot's ``time_boot_ms`` with its UNIX time ``time_unix_usec``
(from GPS; 0 until it has one), so each companion can estimate

    offset(boot) = unix - boot      (µs, a line in boot time: offset and drift)

and stamp its peer states in UNIX time, which every vehicle shares.

Pure: no clocks are read here. The estimate is Theil-Sen over a window of
samples (the median of the pairwise slopes of samples at least ``min_span_s``
apart, then the median intercept): robust to a minority of bad samples and to
the millisecond quantisation of ``time_boot_ms``. A jump of the UNIX time (the
GPS time arriving, a clock set) is taken after ``jump_confirm`` samples in a row
agree on it. Samples with exactly one offset give exactly that offset (integer
arithmetic in µs), so the bundled SITL in lockstep is exact.
"""

from __future__ import annotations

from collections import deque
from statistics import median

AUTOPILOT, UNIX = 0, 1  # time bases, as in the payload (companion.peers.codec)
BASE_NAMES = {AUTOPILOT: "autopilot time", UNIX: "UNIX time"}


class UnixClock:
    def __init__(self, window: int = 60, min_span_s: float = 10.0, jump_s: float = 0.5,
                 jump_confirm: int = 3, max_drift_ppm: float = 50000.0):
        self._samples: deque = deque(maxlen=window)  # (boot µs, offset µs)
        self._suspects: list = []  # samples far off the estimate, in a row
        self.min_span_us = int(min_span_s * 1e6)
        self.jump_us = int(jump_s * 1e6)
        self.jump_confirm = jump_confirm
        self.max_slope = max_drift_ppm * 1e-6
        self.slope = 0.0  # drift of the offset, µs per µs of boot time
        self.intercept = 0.0  # offset at boot 0, µs
        self.samples = 0  # taken
        self.ignored = 0  # time_unix_usec == 0 (no GPS time yet) or going back in boot time
        self.jumps = 0

    @property
    def known(self) -> bool:
        return bool(self._samples)

    def feed(self, time_unix_usec: int, time_boot_ms: int) -> bool:
        """One SYSTEM_TIME; whether it was taken into the estimate."""
        unix, boot = int(time_unix_usec), int(time_boot_ms) * 1000
        if unix <= 0 or (self._samples and boot <= self._samples[-1][0]):
            self.ignored += 1
            return False
        sample = (boot, unix - boot)
        if self._samples and abs(sample[1] - self.offset_us(boot)) > self.jump_us:
            self._suspects.append(sample)
            if len(self._suspects) < self.jump_confirm:
                return False
            self._samples.clear()  # the UNIX time jumped: start again from the new samples
            self._samples.extend(self._suspects)
            self.jumps += 1
        else:
            self._samples.append(sample)
        self._suspects = []
        self.samples += 1
        self._fit()
        return True

    def _fit(self) -> None:
        pts = list(self._samples)
        slopes = [(o2 - o1) / (b2 - b1) for i, (b1, o1) in enumerate(pts) for b2, o2 in pts[i + 1:]
                  if b2 - b1 >= self.min_span_us]
        slope = median(slopes) if slopes else 0.0
        self.slope = max(-self.max_slope, min(self.max_slope, slope))
        if self.slope == 0.0:  # exact in integers: the SITL in lockstep gives one offset
            self.intercept = median(o for _, o in pts)
        else:
            self.intercept = median(o - self.slope * b for b, o in pts)

    def offset_us(self, boot_us: int) -> int:
        """UNIX minus autopilot time (µs) at autopilot time ``boot_us``."""
        if self.slope == 0.0:
            return int(round(self.intercept))
        return int(round(self.intercept + self.slope * boot_us))

    def to_unix_us(self, boot_us: int) -> int:
        """The UNIX time (µs) of autopilot time ``boot_us``; call only when ``known``."""
        return int(boot_us) + self.offset_us(int(boot_us))

    def describe(self) -> str:
        if not self.known:
            return "no SYSTEM_TIME with a UNIX time yet"
        b = self._samples[-1][0]
        return (f"UNIX - autopilot time {self.offset_us(b) * 1e-6:.3f} s, drift {self.slope * 1e6:+.1f} ppm "
                f"({len(self._samples)} samples)")
