"""The live view and logs in Foxglove (issue 24): ``quadswarm run --mcap`` read back with the
``mcap`` reader, ``quadswarm run --live`` through a raw Foxglove WebSocket client, and
``quadswarm swarm watch`` hearing the four-vehicle reconfiguration over Zenoh."""

import asyncio
import base64
import json
import signal
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from conftest import MISSIONS
from harness import free_tcp_port, mission_port_base, quadswarm

from sitl.runner.series import read_series

pytestmark = pytest.mark.slow

IDS = ["Q1", "Q2", "Q3", "Q4"]
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # the SDK's name for it, and the older one
PER_TICK = ["/tf", "/scene", "/paths", "/pairs"] + [f"/vehicles/{v}/pose" for v in IDS]


def reconfiguration(tmp_path, seconds: float) -> tuple:
    """The paper's reconfiguration, shortened: (its file, its log rate)."""
    d = yaml.safe_load((MISSIONS / "paper_reconfiguration.yaml").read_text())
    d["duration_s"] = seconds
    d["success"] = {"goal_tolerance_m": None, "min_pair_distance_m": None, "pairs_not_closer_than_start": []}
    path = tmp_path / "reconfiguration.yaml"
    path.write_text(yaml.safe_dump(d))
    return path, d["simulation"]["log_rate_hz"]


def csvs(out) -> dict:
    return {vid: read_series(out / f"{vid}.csv") for vid in IDS}


def protobuf_decoder(name: str, data: bytes):
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory
    return DecoderFactory().decoder_for("protobuf", Schema(id=1, name=name, encoding="protobuf", data=data))


def test_the_mcap_of_the_reconfiguration_holds_a_message_a_csv_row_and_every_schema_decodes(tmp_path):
    from mcap.reader import make_reader
    mission, rate = reconfiguration(tmp_path, 8.0)
    r = quadswarm("run", mission, "--transport", "inproc", "--mcap", "--out", tmp_path / "run", "--quiet")
    assert r.returncode == 0, r.stderr[-2000:]
    series = csvs(tmp_path / "run")
    rows = len(series["Q1"]["t_s"])
    assert rows == int(8.0 * rate) + 1 and all(len(s["t_s"]) == rows for s in series.values())
    topics: dict = {}
    with open(tmp_path / "run" / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {c.topic: summary.statistics.channel_message_counts[i] for i, c in summary.channels.items()}
        for schema, channel, message in reader.iter_messages():  # every message decodes by its schema
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                assert schema.encoding == "protobuf" and schema.name.startswith("foxglove.")
                decoded = protobuf_decoder(schema.name, schema.data)(message.data)
            topics.setdefault(channel.topic, []).append((message.log_time, decoded))
    assert {t: counts[t] for t in PER_TICK} == {t: rows for t in PER_TICK}
    t_ns = [int(round(t * 1e9)) for t in series["Q1"]["t_s"]]
    for vid in IDS:  # the poses: the CSVs' centres of mass, at the CSVs' times (sim time, not wall time)
        poses = topics[f"/vehicles/{vid}/pose"]
        assert [t for t, _ in poses] == t_ns
        got = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in poses])
        s = series[vid]
        assert np.allclose(got, np.c_[s["p_c_n_m"], s["p_c_e_m"], s["p_c_d_m"]], atol=1e-6)
    p_o = {vid: np.c_[s["p_o_n_m"], s["p_o_e_m"], s["p_o_d_m"]] for vid, s in series.items()}
    want = np.linalg.norm(p_o["Q1"] - p_o["Q2"], axis=1)
    got = np.array([m["distance_m"]["Q1_Q2"] for _, m in topics["/pairs"]])
    assert np.allclose(got, want, rtol=1e-6) and topics["/pairs"][0][1]["d_m"] == 10.0


async def _foxglove_client(port: int, topics: list, deadline_s: float) -> tuple:
    """A raw Foxglove WebSocket client: connect (the server comes up with the run), read the
    advertised channels, subscribe to ``topics``, take every message until the server goes."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed
    loop = asyncio.get_running_loop()
    end = loop.time() + deadline_s
    while True:
        try:
            ws = await connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None)
            break
        except OSError:
            assert loop.time() < end, f"no Foxglove server on port {port} within {deadline_s} s"
            await asyncio.sleep(0.1)
    channels: dict = {}
    got: dict = {t: [] for t in topics}
    async with ws:
        assert ws.subprotocol in SUBPROTOCOLS
        while not set(topics) <= set(channels):
            msg = json.loads(await asyncio.wait_for(ws.recv(), end - loop.time()))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        by_id = dict(enumerate(topics))
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]} for i, t in by_id.items()]}))
        try:
            while True:
                msg = await asyncio.wait_for(ws.recv(), end - loop.time())
                if isinstance(msg, bytes) and msg[0] == 0x01:  # message data: sub id, log time (ns), payload
                    sub, t = struct.unpack_from("<IQ", msg, 1)
                    got[by_id[sub]].append((t, msg[13:]))
        except ConnectionClosed:
            pass
    return channels, got


# realtime: whether the client has the last tick's message before the run's server closes depends on the
# host's scheduling (a fresh-venv run got 200 of 201 poses for one vehicle): a race at the end, not fixed yet
@pytest.mark.realtime
def test_live_serves_every_vehicles_pose_at_the_log_rate(tmp_path):
    mission, rate = reconfiguration(tmp_path, 4.0)
    port = free_tcp_port()
    poses = [f"/vehicles/{v}/pose" for v in IDS]
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "run", str(mission), "--transport", "inproc", "--live",
                             "--live-port", str(port), "--live-wait", "120", "--out", str(tmp_path / "run"),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        channels, got = asyncio.run(_foxglove_client(port, poses + ["/pairs"], 180.0))
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err[-2000:]
    series = csvs(tmp_path / "run")
    step_ns = int(round(1e9 / rate))
    for vid, topic in zip(IDS, poses):
        assert channels[topic]["schemaName"] == "foxglove.PoseInFrame"
        stamps = [t for t, _ in got[topic]]
        assert len(stamps) == len(series[vid]["t_s"]), (topic, len(stamps))  # every logged tick, none lost
        assert set(np.diff(stamps)) == {step_ns}  # at the log rate, in sim time
        decode = protobuf_decoder("foxglove.PoseInFrame", base64.b64decode(channels[topic]["schema"]))
        last = decode(got[topic][-1][1]).pose.position
        s = series[vid]
        assert [last.x, last.y, last.z] == pytest.approx([s["p_c_n_m"][-1], s["p_c_e_m"][-1], s["p_c_d_m"][-1]])
    assert len(got["/pairs"]) == len(series["Q1"]["t_s"])
    assert json.loads(got["/pairs"][-1][1])["distance_m"].keys() == {"Q1_Q2", "Q1_Q3", "Q1_Q4", "Q2_Q3", "Q2_Q4",
                                                                      "Q3_Q4"}


def test_swarm_watch_shows_all_four_vehicles_of_the_reconfiguration_over_zenoh(tmp_path):
    from mcap.reader import make_reader
    mission, _ = reconfiguration(tmp_path, 6.0)
    base = mission_port_base(mission)
    watch = subprocess.Popen([sys.executable, "-m", "sitl", "swarm", "watch", str(mission), "--port-base", str(base),
                              "--live-port", "0", "--mcap", str(tmp_path / "watch.mcap")],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list = []
    try:
        r = quadswarm("run", mission, "--out", tmp_path / "run", "--port-base", base, "--quiet")
        assert r.returncode == 0, r.stderr[-2000:]
        watch.send_signal(signal.SIGTERM)
        out, _ = watch.communicate(timeout=30)
        lines = out.splitlines()
    finally:
        watch.kill()
    assert watch.returncode == 0, "\n".join(lines[-20:])
    assert "watch: all 4 vehicles heard: Q1, Q2, Q3, Q4" in lines, "\n".join(lines[-20:])
    last: dict = {}
    with open(tmp_path / "watch.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=[f"/vehicles/{v}/pose" for v in IDS]):
            last[channel.topic.split("/")[2]] = protobuf_decoder(schema.name, schema.data)(message.data)
    assert sorted(last) == IDS
    for vid, s in csvs(tmp_path / "run").items():  # where each vehicle ended, as its peers heard it
        p = last[vid].pose.position
        end = np.array([s["p_o_n_m"][-1], s["p_o_e_m"][-1], s["p_o_d_m"][-1]])
        assert np.linalg.norm(np.array([p.x, p.y, p.z]) - end) < 1.0, vid


def test_watch_names_the_vehicles_it_never_heard(tmp_path):
    mission, _ = reconfiguration(tmp_path, 6.0)
    base = mission_port_base(mission)
    r = quadswarm("swarm", "watch", mission, "--port-base", base, "--live-port", "0", "--duration", "1")
    assert r.returncode == 1 and "watch: never heard Q1, Q2, Q3, Q4" in r.stderr.splitlines(), r.stderr[-2000:]


def test_a_companion_writes_its_own_view_to_an_mcap(tmp_path):
    """``quadswarm companion ... --mcap``: its pose at 20 Hz of its autopilot's time, its phases, the obstacle."""
    from mcap.reader import make_reader

    from companion.runtime.view_log import VIEW_RATE_HZ
    from sitl.mavlink.server import SitlServer
    from sitl.mission import load_mission
    from sitl.ports import free_port_base
    path = MISSIONS / "paper_static_obstacle.yaml"
    base = free_port_base()
    server = SitlServer(load_mission(path), lockstep=True, offboard_port_base=base, local_port_base=base + 40)
    proc = subprocess.Popen([sys.executable, "-m", "companion", "--mission", str(path), "--vehicle", "Q1",
                             "--mavlink", f"udpin:127.0.0.1:{base}", "--lockstep", "--mcap", str(tmp_path / "q1.mcap")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while server.endpoints[0].companion_seen_wall is None:
            assert time.monotonic() < deadline, "the companion never connected"
            server.serve_until(time.monotonic() + 0.05)
        for _ in range(int(8 * 100)):  # 8 s of autopilot time, lockstep
            server.step()
        assert server.autopilots[0].offboard
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        server.close()
    got: dict = {}
    with open(tmp_path / "q1.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            decoded = json.loads(message.data) if channel.message_encoding == "json" else \
                protobuf_decoder(schema.name, schema.data)(message.data)
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
    stamps = [t for t, _ in got["/vehicles/Q1/pose"]]
    assert len(stamps) > 4 * VIEW_RATE_HZ, err[-2000:]
    assert np.median(np.diff(stamps)) == pytest.approx(1e9 / VIEW_RATE_HZ, rel=0.05)  # autopilot time
    assert {len(m.entities) for _, m in got["/scene"]} == {3}  # itself, its goal, the obstacle
    phases = [m.message for _, m in got["/events"]]
    assert "Q1: phase engaged" in phases, phases
