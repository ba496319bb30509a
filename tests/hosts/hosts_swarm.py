"""A swarm spread over hosts (:mod:`hosts_netns`): on each vehicle host one
``quadswarm sitl --vehicles ...`` serving its share of the mission and a companion
process per vehicle (the plugin's :class:`CompanionHandle`, as a user's HIL test
starts one), in Zenoh client mode, connected only to the router host's
``quadswarm router``.

Truth: each SITL writes ``--truth`` (true p_o, NED about the SITL's home, stamped
with the wall UNIX time). All namespaces share the machine's clock, so the hosts'
series are put side by side by wall time, interpolated onto one host's stamps.
"""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from companion.core.step import compile_ahead
from sitl.mission import load_mission
from sitl.testing.handles import CompanionHandle
from sitl.testing.handles import wait_until as wait_for

ROUTER_PORT = 7447
SITL_PORT_BASE = 24540  # inside each host's namespace: no other run shares it
class LogWatch:
    """Tails log files in a thread; every complete line is kept with the wall time
    (time.time()) it was seen at, to within the 10 ms poll."""

    def __init__(self):
        self.files: dict[str, Path] = {}
        self.lines: dict[str, list] = {}
        self._offsets: dict[str, int] = {}
        self._partial: dict[str, str] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def add(self, name: str, path: Path) -> None:
        with self._lock:
            self.files[name], self.lines[name] = Path(path), []
            self._offsets[name], self._partial[name] = 0, ""

    def _run(self) -> None:
        while not self._stop.wait(0.01):
            self.poll()

    def poll(self) -> None:
        with self._lock:
            for name, path in self.files.items():
                try:
                    with open(path, "r", encoding="utf-8", errors="replace") as f:
                        f.seek(self._offsets[name])
                        data = f.read()
                        self._offsets[name] = f.tell()
                except FileNotFoundError:
                    continue
                if not data:
                    continue
                now = time.time()
                text = self._partial[name] + data
                *complete, self._partial[name] = text.split("\n")
                self.lines[name].extend((now, line) for line in complete)

    def find(self, name: str, pattern: str, after: float = 0.0):
        """(time, line) of the first line of ``name`` matching ``pattern`` seen after ``after``."""
        with self._lock:
            for t, line in self.lines.get(name, []):
                if t >= after and re.search(pattern, line):
                    return t, line
        return None

    def text(self, name: str) -> str:
        with self._lock:
            return "\n".join(line for _, line in self.lines.get(name, []))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.poll()


class HostsSwarm:
    """``placement``: host name -> the vehicles it flies; ``router``: the router's host, linked
    to every vehicle host. ``zenoh_config``: host name -> a Zenoh JSON5 file for its companions;
    ``router_config``: the router's."""

    def __init__(self, net, tmp_path: Path, mission_path: Path, placement: dict, router: str = "R",
                 zenoh_config: dict | None = None, router_config: Path | None = None):
        self.net, self.tmp, self.mission_path = net, Path(tmp_path), Path(mission_path)
        self.mission = load_mission(mission_path)
        self.placement, self.router_host = placement, router
        self.zenoh_config, self.router_config = zenoh_config or {}, router_config
        for host in placement:
            net.link(host, router)
        self.watch = LogWatch()
        self.router_proc = None
        self.router_starts = 0
        self.sitls: dict[str, subprocess.Popen] = {}
        self.companions: dict[str, CompanionHandle] = {}
        self._logs = []

    # -- processes ----------------------------------------------------------------
    def _popen(self, host: str, name: str, args) -> subprocess.Popen:
        log = self.tmp / f"{name}.log"
        out = open(log, "w", encoding="utf-8")
        self._logs.append(out)
        self.watch.add(name, log)
        with self.net.hosts[host].inside():
            return subprocess.Popen([sys.executable, "-m", "sitl", *map(str, args)],
                                    stdin=subprocess.DEVNULL, stdout=out, stderr=out)

    def start_router(self, timeout_s: float = 20.0) -> float:
        """Start the router (``router_started``: the wall time) and wait for its 'listening'
        line; the wall time of that line."""
        r = self.net.hosts[self.router_host]
        args = ["router"] + [a for addr in r.addresses.values() for a in ("--listen", f"tcp/{addr}:{ROUTER_PORT}")]
        if self.router_config is not None:
            args += ["--config", self.router_config]
        self.router_starts += 1
        name = f"router{self.router_starts}"
        self.router_started = time.time()
        self.router_proc = self._popen(self.router_host, name, args)
        found = wait_for(lambda: self.watch.find(name, "listening on") or self.router_proc.poll() is not None,
                         timeout_s, "the router's 'listening' line")
        assert found is not True, f"the router exited {self.router_proc.returncode}: {self.watch.text(name)}"
        return found[0]

    def kill_router(self) -> float:
        """SIGKILL (a crash, not a goodbye); the wall time it was dead."""
        self.router_proc.kill()
        self.router_proc.wait(timeout=10)
        return time.time()

    def start_vehicles(self) -> None:
        compile_ahead(self.mission)  # numba's cache warm: four cold compiles at once outlast the barrier
        for host, ids in self.placement.items():
            self.sitls[host] = self._popen(host, f"sitl_{host}", [
                "sitl", self.mission_path, "--vehicles", ",".join(ids), "--speed", "1",
                "--port-base", SITL_PORT_BASE, "--truth", self.tmp / f"truth_{host}.csv"])
            router_addr = self.net.hosts[self.router_host].addresses[host]
            # its endpoints open before its companions start (they wait 10 s for a heartbeat; a
            # first start in a fresh venv imports and compiles for seconds)
            wait_for(lambda host=host, ids=ids: all(self.watch.find(f"sitl_{host}", rf"^{v}: .*MAVLink UDP")
                                                    for v in ids), 60, f"the SITL on host {host} to open")
            for k, vid in enumerate(ids):
                extra = ["--zenoh-mode", "client", "--zenoh-connect", f"tcp/{router_addr}:{ROUTER_PORT}",
                         "--report", str(self.tmp / f"report_{vid}.json")]
                if host in self.zenoh_config:
                    extra += ["--zenoh-config", str(self.zenoh_config[host])]
                with self.net.hosts[host].inside():
                    self.companions[vid] = CompanionHandle(
                        self.mission_path, vid, f"udpin:127.0.0.1:{SITL_PORT_BASE + k}",
                        self.tmp / f"companion_{vid}.log", extra)
                self.watch.add(vid, self.tmp / f"companion_{vid}.log")

    def wait_companions(self, timeout_s: float) -> dict:
        """Every companion's exit code, waiting at most ``timeout_s`` for all of them."""
        wait_for(lambda: all(c.proc.poll() is not None for c in self.companions.values()), timeout_s,
                 "every companion to finish its mission and exit")
        return {vid: c.proc.returncode for vid, c in self.companions.items()}

    def cpu_seconds(self) -> dict:
        """CPU seconds (user + system) each process of the swarm has used so far."""
        procs = {**{f"companion {v}": c.proc for v, c in self.companions.items()},
                 **{f"sitl {h}": p for h, p in self.sitls.items()}, "router": self.router_proc}
        out = {}
        for name, p in procs.items():
            try:
                fields = open(f"/proc/{p.pid}/stat").read().rsplit(")", 1)[1].split()
            except (OSError, AttributeError):
                continue  # exited (and reaped), or never started
            out[name] = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        return out

    def system_of(self, vid: str) -> tuple[str, int]:
        """(host, MAVLink system id) of vehicle ``vid``, from its SITL's 'Q1: px4, system 1, ...' line."""
        host = next(h for h, ids in self.placement.items() if vid in ids)
        found = self.watch.find(f"sitl_{host}", rf"^{vid}: \S+, system (\d+),")
        return host, int(re.search(r"system (\d+)", found[1]).group(1))

    def run_on(self, host: str, args, timeout_s: float) -> subprocess.CompletedProcess:
        """``python -m sitl ARGS`` on ``host`` (a quadswarm command there), to its end."""
        with self.net.hosts[host].inside():
            return subprocess.run([sys.executable, "-m", "sitl", *map(str, args)], capture_output=True, text=True,
                                  timeout=timeout_s, stdin=subprocess.DEVNULL)

    def stop_sitls(self) -> None:
        """End the SITLs (SIGTERM: each closes its truth file); :meth:`truth` then has every row."""
        for p in self.sitls.values():
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)

    def close(self) -> None:
        for c in self.companions.values():
            c.stop()
        for p in [*self.sitls.values(), self.router_proc]:
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        self.watch.close()
        for f in self._logs:
            f.close()

    # -- what happened ------------------------------------------------------------------
    def report(self, vid: str) -> dict:
        return json.loads((self.tmp / f"report_{vid}.json").read_text())

    def logs(self) -> str:
        """Every log's tail, for a failing assertion's message."""
        return "\n".join(f"--- {name}\n" + "\n".join(self.watch.text(name).splitlines()[-15:])
                         for name in self.watch.files)

    def truth(self):
        """(wall times, {vehicle: p_o (T, 3) NED}) on the first host's stamps: the other hosts'
        series interpolated onto them (where they overlap)."""
        series = {}
        for host in self.placement:
            with open(self.tmp / f"truth_{host}.csv", encoding="utf-8") as f:
                for row in csv.DictReader(f):
                    series.setdefault(row["vehicle"], []).append(
                        [float(row["wall_unix_s"]), float(row["p_o_n_m"]), float(row["p_o_e_m"]),
                         float(row["p_o_d_m"])])
        arrays = {vid: np.array(rows) for vid, rows in series.items()}
        first = self.placement[next(iter(self.placement))][0]
        t = arrays[first][:, 0]
        t = t[(t >= max(a[0, 0] for a in arrays.values())) & (t <= min(a[-1, 0] for a in arrays.values()))]
        return t, {vid: np.column_stack([np.interp(t, a[:, 0], a[:, k]) for k in (1, 2, 3)])
                   for vid, a in arrays.items()}


def pair_minima(t, p, d: float, window=None) -> dict:
    """Each pair's closest distance after it first stood d apart (pairs that start inside d
    separate first, as Q1-Q2 do), within ``window`` = (t0, t1) wall times if given:
    {pair: (metres, wall time)}."""
    ids = sorted(p)
    out = {}
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            dist = np.linalg.norm(p[a] - p[b], axis=1)
            apart = np.flatnonzero(dist >= d)
            if not len(apart):
                out[f"{a}-{b}"] = (float(dist.min()), float(t[int(dist.argmin())]))
                continue
            mask = np.arange(len(t)) >= apart[0]
            if window is not None:
                mask &= (t >= window[0]) & (t <= window[1])
            if mask.any():
                k = np.flatnonzero(mask)[int(dist[mask].argmin())]
                out[f"{a}-{b}"] = (float(dist[k]), float(t[k]))
    return out
