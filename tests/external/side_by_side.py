"""The side-by-side of a script's flights (tests/external/mavsdk_scripts.py): real PX4 SIH's ground
truth from its ULog (vehicle_local_position_groundtruth, pyulog in the test extra), and the
issue-25 targets against it: each phase's figure within 20 % or 0.3 m (times within 20 %), the
path's RMS distance from the real one at most 0.5 m, landed and disarmed."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
from mavsdk_scripts import Flight, figures

# figure -> kind: "m" a displacement (20 % or 0.3 m), "s" a time (20 %), None: reported only
PHASES = {
    "offboard_velocity": {"up_m": "m", "north_m": "m", "end_time_s": None},
    "takeoff_goto_rtl": {"takeoff_time_s": "s", "takeoff_up_m": "m", "goto_time_s": "s", "goto_east_m": "m",
                         "goto_overshoot_m": None, "rtl_max_up_m": "m", "rtl_landed_from_launch_m": None,
                         "end_time_s": "s"},
    "mission": {"wp1_time_s": "s", "wp2_time_s": "s", "wp3_time_s": "s", "end_error_m": None, "end_time_s": None},
}
PATH_RMS_M = 0.5


def newest_ulog(root: Path) -> Path:
    logs = sorted(Path(root).glob("log/*/*.ulg"), key=lambda p: p.stat().st_mtime)
    if not logs:
        raise FileNotFoundError(f"no ULog under {root}/log")
    return logs[-1]


def with_truth(flight: Flight, ulog: Path) -> Flight:
    """The flight with SIH's ground truth as its trace (same clock: PX4's boot time), from its
    first phase on, shifted to where the estimate put it then; its figures recomputed."""
    from pyulog import ULog
    d = ULog(str(ulog), ["vehicle_local_position_groundtruth"]).get_dataset("vehicle_local_position_groundtruth").data
    t = d["timestamp"] * 1e-6
    t0 = min(flight.marks.values())
    keep = (t >= t0 - 1.0) & (t <= flight.marks["end"] + 0.5)
    truth = np.column_stack([t[keep], d["x"][keep], d["y"][keep], d["z"][keep]])
    out = copy.deepcopy(flight)
    out.trace = truth.tolist()
    truth[:, 1:] += flight.position_at(t0) - out.position_at(t0)
    out.trace, out.figures = truth.tolist(), {}
    return figures(out)


def path_rms(real: Flight, sim: Flight) -> float:
    """RMS over the simulated path of each point's distance to the nearest point of the real path,
    both about their launch points."""
    a, b = [np.asarray(f.trace)[np.asarray(f.trace)[:, 0] >= min(f.marks.values())] for f in (real, sim)]
    a = a[:, 1:] - real.position_at(min(real.marks.values()))
    b = b[:, 1:] - sim.position_at(min(sim.marks.values()))
    d = np.sqrt(((b[:, None, :] - a[None, ::2, :]) ** 2).sum(axis=2)).min(axis=1)
    return float(np.sqrt(np.mean(d ** 2)))


def near(kind, sim: float, real: float) -> bool:
    if kind == "m":
        return abs(sim - real) <= max(0.2 * abs(real), 0.3)
    return abs(sim - real) <= 0.2 * abs(real)


def compare(real: Flight, sims: dict, phases: dict = PHASES) -> tuple[list, list]:
    """(table rows [figure, real, sim per label...], misses) for ``sims`` {label: Flight};
    ``phases``: script -> {figure: kind} (ArduCopter's: tests/external/ardu_scripts.py)."""
    rows, misses = [], []
    for name, kind in phases[real.script].items():
        r = real.figures[name]
        rows.append([name, r, *[s.figures[name] for s in sims.values()]])
        for label, s in sims.items():
            if kind and not (math.isfinite(s.figures[name]) and near(kind, s.figures[name], r)):
                misses.append(f"{real.script} {label}: {name} {s.figures[name]:.2f} against real {r:.2f}")
    rows.append(["path RMS (m)", 0.0, *[path_rms(real, s) for s in sims.values()]])
    for label, s in sims.items():
        if path_rms(real, s) > PATH_RMS_M:
            misses.append(f"{real.script} {label}: path RMS {path_rms(real, s):.2f} m")
    return rows, misses


def table(rows, labels) -> str:
    head = "| figure | " + " | ".join(labels) + " |\n|---|" + "---|" * len(labels) + "\n"
    return head + "\n".join("| " + r[0] + " | " + " | ".join(f"{v:.2f}" for v in r[1:]) + " |" for r in rows)
