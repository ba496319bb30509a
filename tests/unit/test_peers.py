import numpy as np
import pytest

from companion.peers.codec import SIZE, PayloadError, decode, encode
from companion.peers.table import PeerTable


def test_payload_round_trip_and_size():
    data = encode("Q2", 7, 1_234_567, [1.0, 2.0, -3.0], [0.1, 0.2, 0.3])
    assert len(data) == SIZE == 80
    s = decode(data, "Q2")
    assert s.vehicle_id == "Q2" and s.seq == 7 and s.time_us == 1_234_567
    assert np.allclose(s.position, [1, 2, -3]) and np.allclose(s.velocity, [0.1, 0.2, 0.3])


@pytest.mark.parametrize("mutate,reason", [
    (lambda b: b[:-1], "bad_size"),
    (lambda b: b"XX" + b[2:], "bad_magic"),
    (lambda b: b[:2] + bytes([9]) + b[3:], "bad_version"),
    (lambda b: b[:3] + bytes([1]) + b[4:], "bad_frame"),
])
def test_bad_payloads_are_rejected_with_a_reason(mutate, reason):
    data = encode("Q2", 1, 0, [0, 0, 0], [0, 0, 0])
    with pytest.raises(PayloadError) as exc:
        decode(mutate(data), "Q2")
    assert exc.value.reason == reason


def test_table_counts_drops_and_rejects_impostors():
    t = PeerTable("Q1")
    assert t.on_payload("Q2", encode("Q3", 1, 0, [0, 0, 0], [0, 0, 0]), 0.0) is None
    assert t.on_payload("Q2", b"\x00" * 5, 0.0) is None
    assert t.on_payload("Q2", encode("Q2", 1, 0, [np.nan, 0, 0], [0, 0, 0]), 0.0) is None
    assert t.dropped == {"id_mismatch": 1, "bad_size": 1, "not_finite": 1}
    assert t.on_payload("Q2", encode("Q2", 2, 2_000_000, [5, 0, 0], [0, 0, 0]), 2.0) is not None
    assert t.on_payload("Q2", encode("Q2", 1, 1_000_000, [9, 0, 0], [0, 0, 0]), 2.1) is None
    assert t.dropped["out_of_order"] == 1
    assert t.on_payload("Q1", encode("Q1", 1, 0, [0, 0, 0], [0, 0, 0]), 0.0) is None  # own echo


def test_stale_peer_is_avoided_with_a_growing_margin_then_dropped():
    t = PeerTable("Q1", stale_after_s=0.5, lost_after_s=3.0, speed_bound=3.5)
    t.on_token("Q2", True)
    t.on_payload("Q2", encode("Q2", 1, 10_000_000, [5, 0, 0], [0, 0, 0]), 10.0)
    pos, rad, ids, _ = t.avoidance_set(10.2, d=10.0)
    assert ids == ["Q2"] and np.allclose(pos, [[5, 0, 0]]) and rad[0] == 10.0
    assert t.status("Q2", 10.2) == "fresh"
    _, rad, _, _ = t.avoidance_set(11.5, d=10.0)
    assert rad[0] == pytest.approx(10.0 + 3.5 * 1.0) and t.status("Q2", 11.5) == "stale"
    t.on_token("Q2", False)  # the process went away: still avoided until the timeout
    assert ("token lost", "Q2") in t.events
    _, rad2, ids, _ = t.avoidance_set(12.0, d=10.0)
    assert ids == ["Q2"] and rad2[0] > rad[0]
    pos, rad, ids, _ = t.avoidance_set(13.5, d=10.0)
    assert ids == [] and t.status("Q2", 13.5) == "lost"
