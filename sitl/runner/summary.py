"""The mission summary: figures from the recorded series, and the mission's
own success criteria. Distances and errors are those of p_o, in metres."""

from __future__ import annotations

import math
import warnings

import numpy as np

SCHEMA_VERSION = 1


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _nan(fn, a):
    """fn (nanmin/nanmax/nanmean) of a, NaN when a holds no number (no warning)."""
    a = np.asarray(a, float)
    if a.size == 0 or not np.isfinite(a).any():
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(fn(a))


def _time_to_goal(t, err, tol) -> float | None:
    """First time after which the error stays within tol to the end."""
    outside = np.flatnonzero(err > tol)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(err) - 1:
        return None
    return float(t[outside[-1] + 1])


def summarize(mission, series, transport: str, wall_time_s: float,
              interrupted: bool = False, extra: dict | None = None,
              stopped_by: str | None = None) -> dict:
    spec = mission.spec
    succ = spec.success
    af = mission.airframe
    t = series["t"]
    if len(t) == 0:
        return {"schema_version": SCHEMA_VERSION, "mission": spec.name, "passed": False,
                "transport": transport, "interrupted": interrupted, "sim_time_s": 0.0,
                "duration_s": spec.simulation.duration_s, "wall_time_s": wall_time_s,
                "real_time_factor": None, "vehicles": {}, "pairs": {}, "obstacles": {},
                "failures": [stopped_by or "stopped before the first control step"], **(extra or {})}
    p_o = series["p_o"]
    err = np.linalg.norm(p_o - series["p_d"], axis=-1)  # (K, N)
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (series["q"][..., 1] ** 2 + series["q"][..., 2] ** 2), -1, 1)))
    rate = np.linalg.norm(series["omega"], axis=-1)
    airborne = series["p_c"][..., 2] < -0.05
    sim_time = float(t[-1]) if len(t) else 0.0
    tail = t >= sim_time - min(5.0, 0.1 * sim_time)
    tol = succ.goal_tolerance_m if succ.goal_tolerance_m is not None else 0.2
    failures: list[str] = []

    vehicles = {}
    for i, v in enumerate(mission.vehicles):
        after = t >= succ.tracking_after_s
        fin = _f(err[-1, i])
        veh = {
            "final_error_m": fin,
            "reached": bool(fin is not None and fin < tol),
            "time_to_goal_s": _time_to_goal(t, err[:, i], tol),
            "max_tilt_deg": _f(_nan(np.nanmax, tilt[:, i])),
            # in flight: a vehicle resting on the ground before take-off may be told zero thrust
            "min_thrust_n": _f(_nan(np.nanmin, series["thrust_cmd"][airborne[:, i], i])),
            "max_thrust_n": _f(_nan(np.nanmax, series["thrust_cmd"][:, i])),
            "max_tracking_error_after_m": _f(_nan(np.nanmax, err[after, i])),
            "final_body_rate_rad_s": _f(_nan(np.nanmean, rate[tail, i])),
            "max_reference_error_m": _f(_nan(np.nanmax, np.linalg.norm(p_o[:, i] - series["p_r"][:, i], axis=-1))),
        }
        vehicles[v.id] = veh
        if succ.goal_tolerance_m is not None and not veh["reached"]:
            failures.append(f"{v.id}: final error {fin:.3f} m >= goal tolerance {tol} m")
        if succ.tracking_error_max_m is not None and (veh["max_tracking_error_after_m"] or 0) > succ.tracking_error_max_m:
            failures.append(f"{v.id}: tracking error {veh['max_tracking_error_after_m']:.3f} m after "
                            f"{succ.tracking_after_s} s > {succ.tracking_error_max_m} m")
        if succ.max_tilt_deg is not None and (veh["max_tilt_deg"] or 0.0) > succ.max_tilt_deg:
            failures.append(f"{v.id}: tilt {veh['max_tilt_deg']:.1f} deg > {succ.max_tilt_deg} deg")
        if succ.thrust_within_rotor_limits and veh["min_thrust_n"] is not None and not (
                0.0 < veh["min_thrust_n"] and veh["max_thrust_n"] <= af.max_total_thrust):
            failures.append(f"{v.id}: thrust {veh['min_thrust_n']:.2f}..{veh['max_thrust_n']:.2f} N "
                            f"outside (0, {af.max_total_thrust:.2f}] N")
        if succ.final_body_rate_max_rad_s is not None and (veh["final_body_rate_rad_s"] or 0.0) > succ.final_body_rate_max_rad_s:
            failures.append(f"{v.id}: final body rate {veh['final_body_rate_rad_s']:.3f} rad/s > "
                            f"{succ.final_body_rate_max_rad_s} rad/s")

    exempt = {tuple(sorted(p)) for p in succ.pairs_not_closer_than_start}
    pairs = {}
    ids = mission.vehicle_ids
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            d = np.linalg.norm(p_o[:, i] - p_o[:, j], axis=-1)
            k = int(np.nanargmin(d))
            name = f"{ids[i]}-{ids[j]}"
            pairs[name] = {"initial_distance_m": _f(d[0]), "min_distance_m": _f(d[k]),
                           "time_of_min_s": _f(t[k])}
            if tuple(sorted((ids[i], ids[j]))) in exempt:
                if d[k] < d[0] - succ.start_distance_tolerance_m:
                    failures.append(f"{name}: min distance {d[k]:.3f} m < start distance {d[0]:.3f} m")
            elif succ.min_pair_distance_m is not None and d[k] < succ.min_pair_distance_m:
                failures.append(f"{name}: min distance {d[k]:.3f} m < {succ.min_pair_distance_m} m")

    obstacles = {}
    for k_obs, oid in enumerate(mission.obstacle_ids):
        d = np.linalg.norm(p_o - mission.obstacles[k_obs], axis=-1)  # (K, N)
        m = float(np.nanmin(d))
        obstacles[oid] = {"min_distance_m": m,
                          "by_vehicle": {vid: _f(np.nanmin(d[:, i])) for i, vid in enumerate(ids)}}
        if succ.obstacle_min_distance_m is not None and m < succ.obstacle_min_distance_m:
            failures.append(f"{oid}: min distance {m:.3f} m < {succ.obstacle_min_distance_m} m")
        if succ.obstacle_min_distance_below_m is not None and m >= succ.obstacle_min_distance_below_m:
            failures.append(f"{oid}: min distance {m:.3f} m, expected below {succ.obstacle_min_distance_below_m} m")

    if stopped_by is not None:  # first: the reason the flight ended early
        failures.insert(0, stopped_by)
    if interrupted:
        failures.append("interrupted before the end of the mission")
    duration = spec.simulation.duration_s
    summary = {
        "schema_version": SCHEMA_VERSION,
        "mission": spec.name,
        "passed": not failures,
        "transport": transport,
        "interrupted": interrupted,
        "sim_time_s": sim_time,
        "duration_s": duration,
        "wall_time_s": wall_time_s,
        "real_time_factor": sim_time / wall_time_s if wall_time_s > 0 else None,
        "vehicles": vehicles,
        "pairs": pairs,
        "obstacles": obstacles,
        "failures": failures,
    }
    if extra:
        summary.update(extra)
    return summary
