"""Two-camera pairing by capture time: tolerance, drops, duplicates, late frames."""

from __future__ import annotations

import pytest

from cchp.core.errors import DataError
from collect.pairing import FramePairer

P = 1 / 30
NS = int(1e9 / 30)


def _feed(pairer, t0, t1):
    out = []
    for i in range(max(len(t0), len(t1))):
        if i < len(t0):
            out += pairer.push(0, t0[i], ("a", i))
        if i < len(t1):
            out += pairer.push(1, t1[i], ("b", i))
    return out


def test_pairs_within_half_a_period():
    pr = FramePairer(("cam0", "cam1"), P)
    t0 = [i * NS for i in range(10)]
    t1 = [i * NS + NS // 3 for i in range(10)]
    pairs = _feed(pr, t0, t1)
    assert len(pairs) == 10 and all(p.items[0][1] == p.items[1][1] for p in pairs)
    assert pr.counts() == {"cam0": {"drop": 0, "duplicate": 0, "late": 0},
                           "cam1": {"drop": 0, "duplicate": 0, "late": 0}}
    assert pairs[3].t_ns == (t0[3] + t1[3]) // 2


def test_dropped_frame_counts_gap_and_unpaired_partner():
    pr = FramePairer(("cam0", "cam1"), P)
    pairs = []
    for i in range(10):
        if i != 4:  # cam0 lost frame 4
            pairs += pr.push(0, i * NS, i)
        pairs += pr.push(1, i * NS, i)
    pr.finish()
    assert len(pairs) == 9
    c = pr.counts()
    assert c["cam0"]["drop"] == 1 and c["cam1"]["drop"] == 1
    kinds = {(e.source, e.kind) for e in pr.pop_events()}
    assert ("cam0", "drop") in kinds and ("cam1", "drop") in kinds
    assert pr.pop_events() == []


def test_duplicate_and_late_frames():
    pr = FramePairer(("cam0", "cam1"), P)
    pr.push(0, 0, 0, recv_ns=0)
    pr.push(0, 0, 1)  # same capture time again
    pr.push(1, 0, 0)
    pr.push(0, NS, 2, recv_ns=NS + 5 * NS)  # received five periods late
    c = pr.counts()
    assert c["cam0"]["duplicate"] == 1 and c["cam0"]["late"] == 1


def test_pairs_always_within_tolerance():
    pr = FramePairer(("cam0", "cam1"), P)
    pairs = _feed(pr, [i * NS for i in range(5)], [i * NS + int(0.6 * NS) for i in range(5)])
    # b_i is 0.6 periods after a_i but 0.4 before a_{i+1}: it pairs with the next frame
    assert [(p.items[0][1], p.items[1][1]) for p in pairs] == [(1, 0), (2, 1), (3, 2), (4, 3)]
    assert all(abs(p.t_ns_each[0] - p.t_ns_each[1]) <= NS // 2 for p in pairs)
    assert pr.counts()["cam0"]["drop"] == 1


def test_bad_config():
    with pytest.raises(DataError):
        FramePairer(("a", "b"), 0.0)
