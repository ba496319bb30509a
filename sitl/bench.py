"""``quadswarm bench``: speed and memory, measured in one run on this machine.

(a) one vehicle's physics step (rate loop + mixer + RK4) against RotorPy 3.0
    ``Multirotor.step`` with ``cmd_ctbr`` at the same dt, both errors against a
    fine-step reference of the same manoeuvre (optional extra ``bench``);
(b) batched physics, vehicle-steps/s for 1..1000 vehicles, per back end;
(c) the full stack in lockstep (SITL + one companion process per vehicle,
    MAVLink + Zenoh): real-time factor for 1, 4 and 16 vehicles (swarms also
    with peers shared at 25 Hz), and the Zenoh lockstep exchange alone (the
    companions' publish-and-wait with nothing else), which bounds it;
(d) real time: how many vehicles hold 100 Hz control over 500 Hz physics,
    with p50/p99 control-period jitter and latencies;
(e) peak RSS per companion process and SITL memory per vehicle.

Figures are printed and written as JSON; nothing here asserts a speed.
"""

from __future__ import annotations

import copy
import datetime as _dt
import json
import os
import queue
import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import yaml

from companion.mission import load_mission, parse_mission
from sitl.vehicle import kernels
from sitl.vehicle.dynamics import QuadrotorDynamics, initial_state
from sitl.vehicle.inner_loop import InnerLoop

DT = 0.002  # s, the SITL's physics step (500 Hz)
ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "mission_configs"


# -- (a) one vehicle against RotorPy ---------------------------------------------

def _manoeuvre(t: float, hover_n: float):
    """Body rates (FRD, rad/s) and thrust (N): a smooth 3-axis manoeuvre."""
    rates = np.array([0.6 * np.sin(3.0 * t), 0.5 * np.sin(2.0 * t + 0.5), 0.4 * np.sin(1.3 * t)])
    return rates, hover_n * (1.0 + 0.15 * np.sin(2.5 * t))


def _hovering(airframe):
    """(hover thrust N, the state: 10 m up, level, rotors at hover speed)."""
    hover = airframe.mass * 9.81
    x = initial_state([[0.0, 0.0, -10.0]])
    x[:, 13:17] = np.sqrt(hover / airframe.thrust_coefficients.sum())
    return hover, x


def _ours(airframe, steps: int, backend: str):
    """Our inner loop at DT, one call per step (as RotorPy's step) -> (steps/s, positions)."""
    hover, x = _hovering(airframe)
    loop = InnerLoop(airframe, DT, 1, 1, motor_lag=True, backend=backend)
    active, idle, fixed = np.ones(1, bool), np.zeros(1, bool), np.zeros((1, 4))
    cmds = [_manoeuvre(k * DT, hover) for k in range(steps)]
    path = np.empty((steps, 3))
    t0 = time.perf_counter()
    for k, (rates, thrust) in enumerate(cmds):
        x, _ = loop.tick(x, rates[None], np.array([thrust]), active, fixed, idle)
        path[k] = x[0, 0:3]
    return steps / (time.perf_counter() - t0), path


def _ours_reference(airframe, steps: int, fine: int = 100):
    """The same manoeuvre, command held per DT step, integrated with DT/fine RK4 steps."""
    hover, x = _hovering(airframe)
    loop = InnerLoop(airframe, DT, 1, 1, motor_lag=True, backend="numpy")
    dyn = QuadrotorDynamics(airframe, DT / fine, motor_lag=True)
    path = np.empty((steps, 3))
    for k in range(steps):
        rates, thrust = _manoeuvre(k * DT, hover)
        tau = loop.rate_loop.torque(rates[None], x[:, 10:13], DT)
        rotors = loop.mixer.rotor_speeds(np.column_stack([[thrust], tau]))
        x = dyn.advance(x, rotors, fine)
        path[k] = x[0, 0:3]
    return path


def _rotorpy(steps: int, tight: bool):
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    params = dict(quad_params)
    params["k_w"] = 40.0  # our rate loop's roll/pitch bandwidth (RotorPy's default is 1 1/s)
    w_hover = np.sqrt(params["mass"] * 9.81 / (4 * params["k_eta"]))
    state = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
             "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, w_hover)}
    kwargs = {"method": "RK45", "rtol": 1e-10, "atol": 1e-12} if tight else None
    vehicle = Multirotor(params, initial_state=copy.deepcopy(state), control_abstraction="cmd_ctbr",
                         integrator_kwargs=kwargs)
    hover = params["mass"] * 9.81
    flu = np.array([1.0, -1.0, -1.0])  # FRD rates -> RotorPy's FLU body axes
    cmds = [_manoeuvre(k * DT, hover) for k in range(steps)]
    path = np.empty((steps, 3))
    t0 = time.perf_counter()
    for k, (rates, thrust) in enumerate(cmds):
        state = vehicle.step(state, {"cmd_thrust": thrust, "cmd_w": rates * flu}, DT)
        path[k] = state["x"]
    return steps / (time.perf_counter() - t0), path


def bench_single(airframe, quick: bool) -> dict:
    steps = 500 if quick else 2000
    out = {"dt_s": DT, "steps": steps, "manoeuvre": "3-axis sinusoidal body rates, thrust 1 +- 0.15 hover"}
    ref = _ours_reference(airframe, steps)
    for backend in ("compiled", "numpy"):
        if backend == "compiled" and kernels.rate_mode_tick_compiled is None:
            out["compiled"] = None
            continue
        _ours(airframe, 20, backend)  # warm-up (and compilation)
        rate, path = _ours(airframe, steps, backend)
        out[backend] = {"steps_per_s": rate, "max_position_error_m": float(np.abs(path - ref).max())}
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        out["rotorpy"] = None
        out["note"] = "RotorPy not installed: pip install -e '.[bench]'"
        return out
    rp_rate, rp_path = _rotorpy(steps, tight=False)
    _, rp_ref = _rotorpy(steps, tight=True)
    out["rotorpy"] = {"steps_per_s": rp_rate, "max_position_error_m": float(np.abs(rp_path - rp_ref).max()),
                      "integrator": "solve_ivp RK45 (RotorPy default); reference rtol 1e-10, atol 1e-12"}
    best = out.get("compiled") or out["numpy"]
    out["speedup_vs_rotorpy"] = best["steps_per_s"] / rp_rate
    return out


# -- (b) batched physics -------------------------------------------------------------

def bench_batched(airframe, quick: bool) -> dict:
    rng = np.random.default_rng(1)
    sizes = (1, 10, 100, 1000)
    out = {"substeps_per_call": 5, "rows": []}
    for n in sizes:
        row = {"vehicles": n}
        for backend in ("compiled", "numpy"):
            if backend == "compiled" and kernels.rate_mode_tick_compiled is None:
                row[backend] = None
                continue
            loop = InnerLoop(airframe, DT, 5, n, backend=backend)
            x = initial_state(rng.uniform(-50, 50, (n, 3)) - [0, 0, 60])
            rates = rng.normal(0, 0.3, (n, 3))
            thrust = np.full(n, airframe.mass * 9.81)
            active, idle, fixed = np.ones(n, bool), np.zeros(n, bool), np.zeros((n, 4))
            loop.tick(x, rates, thrust, active, fixed, idle)  # warm-up
            budget = 0.15 if quick else 0.6
            calls, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < budget:
                x, _ = loop.tick(x, rates, thrust, active, fixed, idle)
                calls += 1
            row[backend] = n * 5 * calls / (time.perf_counter() - t0)
        out["rows"].append(row)
    return out


# -- (c)/(d)/(e) the full stack ------------------------------------------------------

def _mission_file(spec: dict, tmp: Path, name: str) -> Path:
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False), encoding="utf-8")
    return path


def _resolved(path: Path, duration_s: float) -> dict:
    spec = load_mission(path).spec.model_dump(mode="json")
    spec["simulation"]["duration_s"] = duration_s
    return spec


def _grid_spec(n: int, duration_s: float) -> dict:
    """n vehicles 20 m apart climbing 5 m, with NSB on (every peer state is exchanged)."""
    base = load_mission(MISSIONS / "paper_reconfiguration.yaml").spec.model_dump(mode="json")
    side = int(np.ceil(np.sqrt(n)))
    base["name"] = f"realtime_{n}"
    base["swarm"] = f"bench{n}"
    base["vehicles"] = [{"id": f"V{i + 1}", "start": [20.0 * (i % side), 20.0 * (i // side), 0.0],
                         "goal": [20.0 * (i % side), 20.0 * (i // side), 5.0]} for i in range(n)]
    base["simulation"]["duration_s"] = duration_s
    base["success"] = {"goal_tolerance_m": None}
    return base


def _run_stack(spec: dict, tmp: Path, lockstep: bool, timing: bool = False):
    from sitl.runner.mavlink_run import run_mavlink
    from sitl.mavlink.timing import TickTiming
    from sitl.ports import free_port_base

    path = _mission_file(spec, tmp, spec["name"])
    mission = parse_mission(spec, str(path), base_dir=tmp)
    run_dir = tmp / f"run_{spec['name']}_{'lock' if lockstep else 'rt'}"
    run_dir.mkdir()
    holder = {}

    def attach(server):
        holder["server"] = server
        if timing:
            server.timing = TickTiming(len(mission.vehicles))

    result, links = run_mavlink(mission, path, None, lockstep=lockstep, speed=1.0,
                                port_base=free_port_base(len(mission.vehicles)),
                                report_dir=run_dir, on_server=attach)
    if result.interrupted:  # Ctrl-C reached the run: stop the bench too
        raise KeyboardInterrupt
    mem = [{k: c["companion"][k] for k in ("peak_rss_mb", "pss_mb", "uss_mb") if k in c["companion"]}
           | {"vehicles": len(mission.vehicles)} for c in links.values() if "companion" in c]
    return mission, result, holder["server"], mem


def bench_full_stack(quick: bool, tmp: Path) -> dict:
    cases = [("paper_circle.yaml", 1), ("paper_reconfiguration.yaml", 4)]
    if not quick:
        cases.append(("swarm16_crossing.yaml", 16))
    duration = 3.0 if quick else 20.0
    rows, rss = [], []
    # every case at every-step sharing (the default), the swarms also at 25 Hz
    runs = [(name, n, None) for name, n in cases] + [(name, n, 25.0) for name, n in cases if n > 1]
    for name, n, share in runs:
        spec = _resolved(MISSIONS / name, duration)
        spec["zenoh"]["share_rate_hz"] = share
        if share:
            spec["name"] = f"{spec['name']}_share{share:g}"
        mission, result, server, peaks = _run_stack(spec, tmp, lockstep=True)
        rss += peaks
        timeouts = sum(ep.counters.lockstep_timeouts for ep in server.endpoints)
        rows.append({"mission": name, "vehicles": n, "share_rate_hz": share,
                     "sim_time_s": result.sim_time_s, "wall_time_s": result.wall_time_s,
                     "real_time_factor": result.sim_time_s / result.wall_time_s,
                     "lockstep_timeouts": timeouts, "stopped_by": result.stopped_by})
    ceiling = bench_exchange_ceiling([n for _, n in cases if n > 1], 300 if quick else 1500)
    return {"first_seconds_of_each_mission": duration, "rows": rows,
            "zenoh_exchange_only": ceiling, "companion_memory": rss}


def _exchange_worker(index: int, n: int, base: int, steps: int, warmup: int, out) -> None:
    """One process of the Zenoh-only lockstep exchange: publish a state, wait for every
    peer's state of the same step, as a companion does, with no MAVLink and no control."""
    from companion.peers.table import PeerTable
    from companion.peers.zenoh_link import ZenohPeers, ZenohSettings
    from sitl.ports import ZENOH_PORT_OFFSET, embedded_zenoh_endpoints
    own = f"V{index}"
    listen, connect = embedded_zenoh_endpoints(base + ZENOH_PORT_OFFSET, index)  # the runner's layout
    settings = ZenohSettings(listen=listen, connect=connect)
    try:
        peers = ZenohPeers(f"exchange{n}-{base}", own, settings, PeerTable(own))
    except Exception:  # noqa: BLE001 - a port taken meanwhile: no figure, not a hang
        out.put((index, None))
        return
    table, others = peers.table, {f"V{j}" for j in range(n)} - {own}
    try:
        if not peers.wait(lambda: len(others - table.alive), 0.0, 30.0):
            out.put((index, None))
            return
        start = None
        for k in range(steps):
            if k == warmup:
                start = time.perf_counter()
            t_us = (k + 1) * 10_000
            for _ in range(50):  # re-sent while a peer's subscription is still on its way
                peers.publish(t_us, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
                if peers.wait(lambda: len(table.missing_states(t_us, others)), t_us * 1e-6, 0.2):
                    break
            else:
                out.put((index, None))
                return
        out.put((index, (steps - warmup) / (time.perf_counter() - start)))
    finally:
        peers.close()


def bench_exchange_ceiling(counts, steps: int) -> list[dict]:
    """Rounds/s of the Zenoh exchange alone, per vehicle count: at 100 Hz control, the
    real-time factor no lockstep run of that many companion processes can pass here."""
    import multiprocessing as mp
    from sitl.ports import free_port_base
    ctx = mp.get_context("spawn")
    rows = []
    for n in counts:
        base, out = free_port_base(n), ctx.Queue()
        procs = [ctx.Process(target=_exchange_worker, args=(i, n, base, steps, steps // 5, out))
                 for i in range(n)]
        for p in procs:
            p.start()
        try:
            rates = [out.get(timeout=120)[1] for _ in procs]
        except queue.Empty:
            rates = [None]
        finally:
            for p in procs:
                p.join(10)
                if p.is_alive():
                    p.kill()
        ok = all(r is not None for r in rates)
        rows.append({"vehicles": n, "rounds_per_s": min(rates) if ok else None,
                     "ceiling_real_time_factor": min(rates) / 100.0 if ok else None})
    return rows


def _timing_figures(server, dt: float) -> dict:
    t0_ms = int(round(server.mission_t0 * 1000)) if server.mission_t0 is not None else 0
    tim = server.timing
    # the window: mission start to 0.5 s before its end (a companion whose clock started a
    # few ticks early has switched to hold by then; its unanswered last ticks are not a miss)
    t1_ms = max(tim.tick_wall) - 500 if tim.tick_wall else 0
    ticks = sorted(w for ms, w in tim.tick_wall.items() if t0_ms <= ms <= t1_ms)
    walls = np.array(ticks)
    jit, lat, act, answered, late = [], [], [], 0, 0
    for i in range(len(tim.latency)):
        stamps = np.array(tim.stamps[i], int)
        keep = (stamps >= t0_ms) & (stamps <= t1_ms)  # answers to the window's ticks
        arr = np.array(tim.arrivals[i])[keep]
        li = np.array(tim.latency[i])[keep]
        answered += len(set(stamps[keep].tolist()))
        late += int(np.sum(li > dt))  # arrived after the next tick had begun
        lat += list(li)
        if arr.size > 1:
            jit += list(np.abs(np.diff(arr) - dt))
        nxt = np.searchsorted(walls, arr)  # the next tick's physics applies the setpoint
        ok = nxt < walls.size
        act += list(walls[nxt[ok]] - arr[ok])
    expected = max(1, walls.size * len(tim.latency))

    def pct(v, q):
        return float(np.percentile(v, q) * 1e3) if len(v) else None

    tick_jit = np.abs(np.diff(walls) - dt) if walls.size > 1 else np.array([])
    return {"jitter_p50_ms": pct(jit, 50), "jitter_p99_ms": pct(jit, 99),
            "state_to_setpoint_p50_ms": pct(lat, 50), "state_to_setpoint_p99_ms": pct(lat, 99),
            "setpoint_to_actuation_p50_ms": pct(act, 50), "setpoint_to_actuation_p99_ms": pct(act, 99),
            "sitl_tick_jitter_p99_ms": pct(tick_jit, 99),
            "answered_fraction": answered / expected, "late_answers": late}


def bench_realtime(quick: bool, tmp: Path, counts=None) -> dict:
    counts = counts or ((1, 2) if quick else (1, 2, 4, 8, 16, 24, 32))
    duration = 3.0 if quick else 10.0
    rows, rss, best = [], [], 0
    for n in counts:
        spec = _grid_spec(n, duration)
        mission, result, server, peaks = _run_stack(spec, tmp, lockstep=False, timing=True)
        rss += peaks
        fig = _timing_figures(server, 1.0 / mission.spec.simulation.control_rate_hz)
        fig["vehicles"] = n
        fig["stopped_by"] = result.stopped_by  # e.g. a companion whose autopilot failed safe
        fig["holds_100hz"] = bool(fig["jitter_p99_ms"] is not None and fig["jitter_p99_ms"] <= 2.0
                                  and fig["answered_fraction"] >= 0.99 and result.stopped_by is None)
        if fig["holds_100hz"]:
            best = max(best, n)
        rows.append(fig)
        if not fig["holds_100hz"] and n >= 8:
            break  # larger swarms only do worse
    return {"criterion": "p99 control-period jitter <= 2 ms and >= 99% of ticks answered",
            "seconds_each": duration, "rows": rows, "largest_count_holding_100hz": best,
            "companion_memory": rss}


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


# -- the command -------------------------------------------------------------------------

def run_bench(quick: bool = False, parts: str = "abcde", out_path: Path | None = None, echo=print) -> dict:
    from companion.mission import load_airframe
    airframe = load_airframe("hummingbird")
    result = {"date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
              "quick": quick, "cpus": os.cpu_count(),
              "compiled_backend": kernels.rate_mode_tick_compiled is not None}

    def save():  # after every part: an interrupted or failed bench keeps what it measured
        if out_path is not None:
            out_path.parent.mkdir(parents=True, exist_ok=True)
            tmp_path = out_path.with_suffix(out_path.suffix + ".tmp")
            tmp_path.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
            os.replace(tmp_path, out_path)

    steps = [("a", "a_single", "(a) one vehicle against RotorPy", lambda tmp: bench_single(airframe, quick)),
             ("b", "b_batched", "(b) batched physics", lambda tmp: bench_batched(airframe, quick)),
             ("c", "c_full_stack", "(c) full stack in lockstep", lambda tmp: bench_full_stack(quick, tmp)),
             ("d", "d_realtime", "(d) real time", lambda tmp: bench_realtime(quick, tmp)),
             ("e", "e_memory", "(e) memory", lambda tmp: _memory(result, tmp))]
    try:
        with tempfile.TemporaryDirectory(prefix="quadswarm-bench-") as tmpdir:
            for letter, key, title, fn in steps:
                if letter in parts:
                    echo(f"{title} ...")
                    result[key] = fn(Path(tmpdir))
                    save()
    except KeyboardInterrupt:
        result["interrupted"] = True
        save()
        raise
    return result


def _memory(result: dict, tmp: Path) -> dict:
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


def table(result: dict):
    """The figures as a rich Table, with the targets beside them."""
    from rich.table import Table
    t = Table(title=f"quadswarm bench ({'quick' if result['quick'] else 'full'}), {result['date_utc']}, "
                    f"{result['cpus']} CPUs")
    t.add_column("figure")
    t.add_column("measured", justify="right")
    t.add_column("target", justify="right")

    def f(v, fmt="{:,.0f}"):
        return "-" if v is None else fmt.format(v)

    a = result.get("a_single")
    if a:
        for name in ("compiled", "numpy", "rotorpy"):
            if a.get(name):
                t.add_row(f"(a) {name}: steps/s, max position error vs fine step",
                          f"{f(a[name]['steps_per_s'])}, {a[name]['max_position_error_m']:.1e} m", "")
        if "speedup_vs_rotorpy" in a:
            t.add_row("(a) speed-up over RotorPy", f(a["speedup_vs_rotorpy"], "{:.1f}x"), ">= 20x")
    b = result.get("b_batched")
    if b:
        for row in b["rows"]:
            t.add_row(f"(b) {row['vehicles']} vehicles: vehicle-steps/s compiled / numpy",
                      f"{f(row['compiled'])} / {f(row['numpy'])}",
                      ">= 1,000,000" if row["vehicles"] == 1000 else "")
    c = result.get("c_full_stack")
    if c:
        targets = {1: ">= 20x (issue 3)", 4: ">= 20x", 16: ">= 5x"}
        for row in c["rows"]:
            share = row.get("share_rate_hz")
            t.add_row(f"(c) lockstep, {row['vehicles']} vehicle(s)"
                      f"{f', peers at {share:g} Hz' if share else ''}: real-time factor",
                      f(row["real_time_factor"], "{:.1f}x"), "" if share else targets.get(row["vehicles"], ""))
        for row in c.get("zenoh_exchange_only", []):
            t.add_row(f"(c) Zenoh exchange alone, {row['vehicles']} processes: rounds/s (ceiling)",
                      f"{f(row['rounds_per_s'])} ({f(row['ceiling_real_time_factor'], '{:.1f}x')})", "")
    d = result.get("d_realtime")
    if d:
        for row in d["rows"]:
            t.add_row(f"(d) real time, {row['vehicles']}: jitter p50/p99, state->setpoint p99, answered",
                      f"{f(row['jitter_p50_ms'], '{:.2f}')}/{f(row['jitter_p99_ms'], '{:.2f}')} ms, "
                      f"{f(row['state_to_setpoint_p99_ms'], '{:.2f}')} ms, {row['answered_fraction']:.1%}",
                      "p99 <= 2 ms")
        t.add_row("(d) largest count holding 100 Hz", str(d["largest_count_holding_100hz"]), ">= 32")
    e = result.get("e_memory")
    if e:
        t.add_row("(e) companion peak RSS, max", f(e["companion_peak_rss_mb_max"], "{:.1f} MB"), "<= 60 MB")
        t.add_row("(e) companion PSS / USS at exit, median",
                  f"{f(e['companion_pss_mb_median'], '{:.1f}')} / {f(e['companion_uss_mb_median'], '{:.1f}')} MB", "")
        t.add_row("(e) SITL per vehicle (heap)", f(e["sitl_kb_per_vehicle"], "{:.1f} kB"), "")
    return t
