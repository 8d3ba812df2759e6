"""derive's one-pass reader decodes what the recording reader decodes, and refuses what it refuses.

(A faster decoder must keep this: orjson, about twice as fast on hand keypoints, reads an integer
beyond 64 bits as a float, where the reader keeps it exact.)
"""

from __future__ import annotations

import pytest

from annotate.derive import prefetch
from collect import RecordingError, RecordingWriter, open_recording


def _recording(path, payloads: list[bytes]):
    with RecordingWriter(path) as w:
        for k, data in enumerate(payloads):
            w.write_encoded("/box/track", "cchp.BoxTrack", data, 1_000 + k)
    return open_recording(path)


def test_prefetch_gives_the_readers_messages_nan_literals_and_big_ints_included(tmp_path):
    payloads = [b'{"a":[1.5,null,-0.0,1e-7],"b":{"c":"d"}}', b'{"x":NaN,"y":-Infinity}',
                b'{"big":123456789012345678901234567890}']
    rec = _recording(tmp_path / "r.mcap", payloads)
    want = list(rec.messages(["/box/track"]))
    got = list(prefetch(rec, ["/box/track"]).messages())
    assert [(m.topic, m.publish_time_ns, m.log_time_ns, m.sequence) for m in got] == \
           [(m.topic, m.publish_time_ns, m.log_time_ns, m.sequence) for m in want]
    assert got[0].data == want[0].data and got[2].data == want[2].data
    assert got[1].data["x"] != got[1].data["x"] and got[1].data["y"] == float("-inf")  # NaN, -inf kept


def test_prefetch_refuses_a_message_that_is_not_json(tmp_path):
    rec = _recording(tmp_path / "r.mcap", [b'{"a":1}', b'{"a":'])
    with pytest.raises(RecordingError, match="not JSON"):
        prefetch(rec, ["/box/track"])
