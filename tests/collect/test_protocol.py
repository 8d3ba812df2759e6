"""Motion labels and the default (paper appendix) protocol."""

import numpy as np
import pytest

from cchp.core.errors import DataError
from collect.protocol import Motion, Protocol, cue_twist, default_protocol, min_jerk_velocity


@pytest.mark.parametrize("label,type_", [("tx+", 1), ("ry-", 1), ("tx+ry-", 2), ("tz-rx+", 2)])
def test_parse_roundtrip(label, type_):
    m = Motion.parse(label)
    assert m.label == label and m.type == type_


@pytest.mark.parametrize("bad", ["", "tx", "qx+", "tx+ty+", "rx+ry-", "tx*", "tx+tx-"])
def test_bad_labels_raise(bad):
    with pytest.raises(DataError):
        Motion.parse(bad)


def test_default_protocol_counts():
    p = default_protocol(seed=3)
    types = [c.motion.type for c in p.cues]
    assert len(p.cues) == 72 and types.count(1) == 24 and types.count(2) == 48
    labels2 = [c.label for c in p.cues if c.motion.type == 2]
    assert len(set(labels2)) == 36
    assert sum(labels2.count(lab) == 2 for lab in set(labels2)) == 12
    assert default_protocol(seed=3) == p and default_protocol(seed=4) != p


def test_min_jerk_integrates_to_amplitude():
    t = np.linspace(0, 5, 5001)
    y = cue_twist(Motion.parse("tx+ry-"), t, 5.0, 0.2, 1.0)
    disp = np.trapezoid(y, t, axis=0)
    np.testing.assert_allclose(disp, [0.2, 0, 0, 0, -1.0, 0], atol=1e-6)
    assert min_jerk_velocity(np.array([-0.1, 1.1])).tolist() == [0.0, 0.0]


def test_protocol_json_roundtrip(tmp_path):
    p = default_protocol(seed=1)
    p.save(tmp_path / "p.json")
    assert Protocol.load(tmp_path / "p.json") == p
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DataError):
        Protocol.load(tmp_path / "bad.json")
