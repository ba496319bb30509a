"""Bench part (e): companion process memory (from the runs' reports) and the SITL's per vehicle."""

from __future__ import annotations

import resource
import tracemalloc
from pathlib import Path

import numpy as np

from companion.mission import parse_mission
from sitl.bench.stack import MISSIONS, _grid_spec, _resolved, _run_stack


def sitl_memory_per_vehicle() -> dict:
    """Python heap of the SITL autopilots (tracemalloc), marginal per vehicle, 1 -> 16."""
    from sitl.mavlink.server import SitlServer
    from sitl.ports import free_port_base
    sizes = {}
    for n in (1, 16):
        spec = _grid_spec(n, 1.0)
        mission = parse_mission(spec, "bench")
        tracemalloc.start()
        server = SitlServer(mission, offboard_port_base=free_port_base(n))
        server.step()
        sizes[n] = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        server.close()
    from sitl.runner.series import DERIVED_FIELDS, SERIES_FIELDS
    floats = sum(int(np.prod(shape)) for k, shape in SERIES_FIELDS.items() if k not in DERIVED_FIELDS)
    return {"sitl_kb_per_vehicle": (sizes[16] - sizes[1]) / 15 / 1024,
            "recorded_series_mb_per_vehicle_per_100_s": floats * 8 * 100 * 100 / 1e6}


def memory(result: dict, tmp: Path) -> dict:
    mem = result.get("c_full_stack", {}).get("companion_memory", []) \
        + result.get("d_realtime", {}).get("companion_memory", [])
    if not mem:  # (e) alone: one 4-vehicle lockstep run
        mem = _run_stack(_resolved(MISSIONS / "paper_reconfiguration.yaml", 2.0), tmp, True)[3]

    def stat(key, fn):
        vals = [m[key] for m in mem if key in m]
        return float(fn(vals)) if vals else None
    return {"companion_peak_rss_mb_max": stat("peak_rss_mb", max),
            "companion_peak_rss_mb_median": stat("peak_rss_mb", np.median),
            "companion_pss_mb_median": stat("pss_mb", np.median),
            "companion_uss_mb_median": stat("uss_mb", np.median),
            "companions_measured": len(mem),
            "bench_process_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            **sitl_memory_per_vehicle()}
