"""The review app's annotations file, and the app driven over its websocket (no browser)."""

from __future__ import annotations

import json
import socket
import time

import msgspec
import numpy as np
import pytest

from annotate.derive import derive
from annotate.review.store import AnnotationStore, default_path
from cchp.core.errors import DataError


def test_store_edits_undo_and_reload(tmp_path):
    path = tmp_path / "annotations.json"
    store = AnnotationStore(path, {"kind": "recording", "name": "a.mcap", "hash": "sha256:aa"})
    store.edit("U01-000", status="accepted")
    store.edit("U01-000", start_s=0.5, end_s=3.0, note="late start")
    store.edit("U01-001", label="tx+ry-")
    again = AnnotationStore(path, {"kind": "recording", "name": "a.mcap", "hash": "sha256:aa"})
    assert again.entry("U01-000") == {"status": "accepted", "start_s": 0.5, "end_s": 3.0, "label": None,
                                      "note": "late start"}
    assert again.undo() == "U01-001" and again.entry("U01-001")["label"] is None
    assert again.undo() == "U01-000" and again.entry("U01-000")["start_s"] is None
    assert AnnotationStore(path, {"hash": "sha256:aa"}).entry("U01-000")["status"] == "accepted"
    assert [p.name for p in tmp_path.iterdir()] == ["annotations.json"]  # no temporary files left


def test_store_rejects_bad_edits_and_foreign_files(tmp_path):
    path = tmp_path / "a.json"
    store = AnnotationStore(path, {"hash": "sha256:aa"})
    for bad in ({"status": "maybe"}, {"label": "up"}, {"start_s": 2.0, "end_s": 1.0}, {"colour": 1}):
        with pytest.raises(DataError):
            store.edit("U01-000", **bad)
    assert not path.exists()
    store.edit("U01-000", status="rejected")
    with pytest.raises(DataError, match="another recording"):
        AnnotationStore(path, {"name": "b.mcap", "hash": "sha256:bb"})
    assert default_path(tmp_path / "rec.mcap").name == "rec.annotations.json"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Client:
    """A minimal viser websocket client: a camera message to register, then GUI updates."""

    def __init__(self, port: int) -> None:
        import viser
        from websockets.sync.client import connect

        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"])
        self._send({"type": "ViewerCameraMessage", "wxyz": [1.0, 0, 0, 0], "position": [1.0, 1, 1], "fov": 1.0,
                    "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0.0, 0, 0],
                    "up_direction": [0.0, 0, 1]})

    def _send(self, msg: dict) -> None:
        self.ws.send(msgspec.msgpack.encode(msg))

    def set(self, handle, value) -> None:
        self._send({"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}})


def _wait_for(cond, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if cond():
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    raise AssertionError("condition not reached")


def test_app_edit_lands_in_the_file_and_survives_reload(small_recording, tmp_path):
    from annotate.review.app import ReviewApp

    ds = tmp_path / "ds"
    derive([small_recording.path], ds)
    before = (ds / "manifest.json").read_bytes()
    app = ReviewApp.open(ds, port=_free_port())
    try:
        assert app.server.get_host() == "127.0.0.1"
        client = _Client(app.port)
        path = ds / "annotations.json"
        client.set(app.g_accept, True)
        _wait_for(lambda: json.loads(path.read_text())["clips"]["U07-000"]["status"] == "accepted")
        client.set(app.g_clip, "U07-002")
        _wait_for(lambda: app.clip.id == "U07-002")
        client.set(app.g_label, "tz-")
        client.set(app.g_relabel, True)
        _wait_for(lambda: json.loads(path.read_text())["clips"]["U07-002"]["label"] == "tz-")
        client.set(app.g_undo, True)
        _wait_for(lambda: "U07-002" not in json.loads(path.read_text())["clips"])
        client.set(app.g_next, True)
        _wait_for(lambda: app.frame == 1)
        client.ws.close()
    finally:
        app.stop()
    assert (ds / "manifest.json").read_bytes() == before  # the data is never edited
    again = ReviewApp.open(ds, port=_free_port())
    try:
        assert again.store.entry("U07-000")["status"] == "accepted"
        assert "accepted" in again.g_info.content
    finally:
        again.stop()


def test_apply_annotations_drops_trims_and_relabels(small_recording, tmp_path):
    from annotate.dataset import ClipDataset
    from annotate.review.store import apply_annotations

    derive([small_recording.path], tmp_path / "ds")
    ds = ClipDataset(tmp_path / "ds")
    store = AnnotationStore(default_path(tmp_path / "ds"), {"kind": "dataset"})
    store.edit("U07-000", status="rejected")
    store.edit("U07-001", status="accepted", start_s=0.5, end_s=1.5)
    store.edit("U07-002", label="tz-")
    out = {c.id: c for c in apply_annotations(ds.clips(), store)}
    assert "U07-000" not in out and len(out) == 3
    c1 = out["U07-001"]
    assert c1.n == 31 and c1.t[0] == 0 and c1.source["trim_s"][0] >= 0.5
    assert (out["U07-002"].label, out["U07-002"].type) == ("tz-", 1)
    assert list(apply_annotations(ds.clips(), store, keep_pending=False)) and \
        [c.id for c in apply_annotations(ds.clips(), store, keep_pending=False)] == ["U07-001"]


def test_review_source_from_a_recording(small_recording):
    from annotate.review.source import load_source

    src = load_source(small_recording.path)
    assert src.kind == "recording" and src.hash.startswith("sha256:") and len(src.clips) == 4
    c = src.clips[0]
    assert c.box_pos.shape == (c.t.size, 3) and c.box_quat.shape == (c.t.size, 4)
    assert c.hand_speed.shape == c.t.shape and np.all(np.isfinite(c.hand_speed))
    assert default_path(small_recording.path).parent == small_recording.path.parent
