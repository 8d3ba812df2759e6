"""The schemas of cchp live's topics (cchp.Twist, cchp.LiveStep): strict, and round trips through a file."""

import os
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cchp.core.errors import DataError
from cchp.live.messages import step_message, twist_message
from cchp.robot.datagram import FLAGS
from collect import RecordingWriter, open_recording, schemas

SETTINGS = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
times = st.integers(0, 2**62)
_TMP = tempfile.TemporaryDirectory(prefix="cchp-schemas-live-")


def _round_trip(topic, schema_name, msgs):
    fd, path = tempfile.mkstemp(suffix=".mcap", dir=_TMP.name)
    os.close(fd)
    with RecordingWriter(path, overwrite=True) as w:
        for t, m in msgs:
            w.write(topic, schema_name, m, t)
    out = list(open_recording(path).messages())
    for m in out:
        schemas.validate(m.schema_name, m.data)
    return out


def test_the_live_schemas_are_registered_valid_and_strict():
    import jsonschema

    for name in ("cchp.Twist", "cchp.LiveStep"):
        jsonschema.Draft202012Validator.check_schema(schemas.schema(name))
    tw = twist_message(5, [0.1, 0, 0, 0, 0, 0.2], "world")
    with pytest.raises(DataError, match="linear"):
        schemas.validate("cchp.Twist", {**tw, "linear": {"x": None, "y": 0.0, "z": 0.0}})  # never a missing twist
    with pytest.raises(DataError):
        schemas.validate("cchp.Twist", {**tw, "extra": 1})
    step = step_message(5, 0, "ok", [], 1000)
    with pytest.raises(DataError, match="seq"):
        schemas.validate("cchp.LiveStep", {**step, "seq": -1})
    with pytest.raises(DataError, match="version"):
        schemas.validate("cchp.LiveStep", {**step, "version": 2})


@SETTINGS
@given(times, arrays(np.float64, (6,), elements=st.floats(-2, 2, allow_nan=False)),
       st.sampled_from(["world", "base_link"]))
def test_twist_round_trip(t, tw, frame):
    (m,) = _round_trip("/live/twist", "cchp.Twist", [(t, twist_message(t, tw, frame))])
    got = [m.data["linear"][k] for k in "xyz"] + [m.data["angular"][k] for k in "xyz"]
    assert got == tw.tolist() and m.data["frame_id"] == frame and m.publish_time_ns == t


@SETTINGS
@given(times, st.integers(0, 2**40), st.sampled_from(["ok", "hand-missing", "hand-lost", "raised"]),
       st.sets(st.sampled_from(sorted(FLAGS))), st.one_of(st.none(), st.integers(0, 10**10)))
def test_live_step_round_trip(t, seq, status, flags, latency):
    (m,) = _round_trip("/live/step", "cchp.LiveStep", [(t, step_message(t, seq, status, flags, latency))])
    assert m.data["seq"] == seq and m.data["policy_status"] == status
    assert m.data["flags"] == sorted(flags) and m.data["latency_ns"] == latency
