"""The review web app (viser): play clips, look at hand and box, accept/reject/trim/relabel/note.

Layout: a clip list (dropdown) with the clip's facts; a timeline (play/pause,
speed, frame slider, frame stepping); edit actions (accept, reject, trim
start/end, relabel, note, undo); two plots (box twist, hand speed); the 3D
view shows the hand skeleton, the box with its trail up to the current frame.

Every action goes through :class:`annotate.review.store.AnnotationStore`,
which saves at once, atomically, to the annotations file beside the data.
The server binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from annotate.review.source import ReviewClip, ReviewSource, load_source
from annotate.review.store import AnnotationStore, default_path
from cchp.core.errors import CchpError
from collect.hand_topology import BONES
from collect.viser_camera import frame_view

if TYPE_CHECKING:
    from viser.uplot import Series

# viser defines a GUI handle's value setter apart from its getter, so mypy reads value as read-only: the
# assignments to it say type: ignore[misc]


class ReviewApp:
    """One review session over ``source`` with edits in ``store``."""

    def __init__(self, source: ReviewSource, store: AnnotationStore, host: str = "127.0.0.1",
                 port: int = 8080) -> None:
        import viser

        self.source, self.store = source, store
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self.clip: ReviewClip = source.clips[0]
        self.frame = 0
        self._build_gui()
        self._show_clip(self.clip.id)
        self._player = threading.Thread(target=self._play_loop, name="review-player", daemon=True)
        self._player.start()

    @classmethod
    def open(cls, source: str | Path, annotations: str | Path | None = None, host: str = "127.0.0.1",
             port: int = 8080) -> "ReviewApp":
        """Load a data set or recording and its annotations file (default beside it), start serving."""
        src = load_source(source)
        store = AnnotationStore(annotations or default_path(Path(source)), src.descriptor())
        return cls(src, store, host, port)

    # -- GUI ------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Clip"):
            self.g_clip = gui.add_dropdown("clip", tuple(c.id for c in self.source.clips))
            self.g_info = gui.add_markdown("")
        with gui.add_folder("Timeline"):
            self.g_play = gui.add_checkbox("play", False)
            self.g_speed = gui.add_slider("speed", 0.1, 4.0, 0.1, 1.0)
            self.g_frame = gui.add_slider("frame", 0, 1, 1, 0)
            self.g_prev = gui.add_button("step back")
            self.g_next = gui.add_button("step forward")
        with gui.add_folder("Edit"):
            self.g_accept = gui.add_button("accept")
            self.g_reject = gui.add_button("reject")
            self.g_start = gui.add_number("start (s)", 0.0, step=1 / 30)
            self.g_end = gui.add_number("end (s)", 1.0, step=1 / 30)
            self.g_trim = gui.add_button("apply start/end")
            self.g_label = gui.add_text("label", "")
            self.g_relabel = gui.add_button("relabel")
            self.g_note = gui.add_text("note", "")
            self.g_save_note = gui.add_button("save note")
            self.g_undo = gui.add_button("undo")
            self.g_status = gui.add_markdown("")
        self.g_clip.on_update(lambda _: self._show_clip(self.g_clip.value))
        self.g_frame.on_update(lambda _: self._show_frame(int(self.g_frame.value)))
        self.g_prev.on_click(lambda _: self._step(-1))
        self.g_next.on_click(lambda _: self._step(1))
        self.g_accept.on_click(lambda _: self._act(status="accepted"))
        self.g_reject.on_click(lambda _: self._act(status="rejected"))
        self.g_trim.on_click(lambda _: self._act(start_s=float(self.g_start.value), end_s=float(self.g_end.value)))
        self.g_relabel.on_click(lambda _: self._act(label=self.g_label.value.strip()))
        self.g_save_note.on_click(lambda _: self._act(note=self.g_note.value))
        self.g_undo.on_click(lambda _: self._undo())
        self.g_plots: list = []

    def _act(self, **fields) -> None:
        with self._lock:
            try:
                self.store.edit(self.clip.id, **fields)
                self._message(f"saved {', '.join(fields)} of {self.clip.id}")
            except CchpError as e:
                self._message(f"**not saved**: {e}")
            self._refresh_info()

    def _undo(self) -> None:
        with self._lock:
            try:
                cid = self.store.undo()
            except CchpError as e:
                self._message(f"**not undone**: {e}")
                return
            if cid is None:
                self._message("nothing to undo")
                return
            self._message(f"undid the last edit of {cid}")
            if cid != self.clip.id:
                self.g_clip.value = cid  # type: ignore[misc]  # shows it through the dropdown's callback
            else:
                self._show_clip(cid)

    def _message(self, text: str) -> None:
        self.g_status.content = text

    # -- showing --------------------------------------------------------------------
    def _show_clip(self, clip_id: str) -> None:
        with self._lock:
            self.clip = self.source.clip(clip_id)
            self.store.refresh()  # another session may have edited since
            c, e = self.clip, self.store.entry(clip_id)
            self.g_frame.max = c.t.size - 1
            self.g_start.value = float(c.t[0] if e["start_s"] is None else e["start_s"])  # type: ignore[misc]
            self.g_end.value = float(c.t[-1] if e["end_s"] is None else e["end_s"])  # type: ignore[misc]
            self.g_label.value = e["label"] or c.label  # type: ignore[misc]
            self.g_note.value = e["note"]  # type: ignore[misc]
            self._refresh_info()
            self._plot(c)
            self.server.scene.add_line_segments(
                "/box_trail_full", np.stack([c.box_pos[:-1], c.box_pos[1:]], axis=1),
                colors=(170, 170, 200), thickness=1.0, thickness_units="screen")
            self.g_frame.value = 0  # type: ignore[misc]
            self._show_frame(0)
            frame_view(self.server, np.concatenate([c.x.reshape(-1, 3), c.box_pos]))  # the hand and the box fill the view

    def _refresh_info(self) -> None:
        c, e = self.clip, self.store.entry(self.clip.id)
        flags = ", ".join(c.flags) or "none"
        self.g_info.content = (f"**{c.id}** user {c.user}  \nlabel `{e['label'] or c.label}` (cue `{c.label}`, "
                               f"type {c.type})  \n{c.t.size} frames, {c.t[-1] - c.t[0]:.2f} s  \n"
                               f"status **{e['status']}**  \nflags: {flags}")

    def _plot(self, c: ReviewClip) -> None:
        for p in self.g_plots:
            p.remove()
        gui = self.server.gui
        names = ("vx", "vy", "vz", "wx", "wy", "wz")
        colors = ("#d62728", "#2ca02c", "#1f77b4", "#ff9896", "#98df8a", "#aec7e8")
        curves: list[Series] = [{"label": n, "stroke": col, "width": 1.5} for n, col in zip(names, colors)]
        series: tuple[Series, ...] = ({"label": "t (s)"}, *curves)
        self.g_plots = [
            gui.add_uplot(data=(c.t,) + tuple(c.y[:, i] for i in range(6)), series=series,
                          title="box twist (m/s, rad/s)", aspect=1.6),
            gui.add_uplot(data=(c.t, c.hand_speed), series=({"label": "t (s)"},
                                                             {"label": "hand speed (m/s)", "stroke": "#9467bd"}),
                          title="hand speed (m/s)", aspect=2.0)]

    def _show_frame(self, k: int) -> None:
        with self._lock:
            c = self.clip
            k = int(np.clip(k, 0, c.t.size - 1))
            self.frame = k
            scene = self.server.scene
            pts = c.x[k]
            ok = np.all(np.isfinite(pts), axis=1)
            scene.add_point_cloud("/hand/points", pts[ok] if ok.any() else np.zeros((0, 3)),
                                  colors=(230, 120, 40), point_size=0.012)
            bones = [(a, b) for a, b in BONES if ok[a] and ok[b]]
            segs = np.array([[pts[a], pts[b]] for a, b in bones]).reshape(-1, 2, 3)
            scene.add_line_segments("/hand/bones", segs, colors=(240, 180, 90), thickness=2.0,
                                    thickness_units="screen")
            q = c.box_quat[k]
            scene.add_box("/box", dimensions=(0.12, 0.12, 0.12), color=(90, 140, 220), opacity=0.6,
                          position=tuple(c.box_pos[k]), wxyz=(q[3], q[0], q[1], q[2]))
            trail = c.box_pos[: k + 1]
            if len(trail) > 1:
                scene.add_line_segments("/box_trail", np.stack([trail[:-1], trail[1:]], axis=1),
                                        colors=(40, 80, 200), thickness=3.0, thickness_units="screen")

    def _step(self, d: int) -> None:
        self.g_play.value = False  # type: ignore[misc]
        self.g_frame.value = int(np.clip(self.frame + d, 0, self.clip.t.size - 1))  # type: ignore[misc]

    def _play_loop(self) -> None:
        while not self._stop.is_set():
            c = self.clip
            dt = float(np.median(np.diff(c.t))) if c.t.size > 1 else 1 / 30
            if self.g_play.value:
                nxt = self.frame + 1 if self.frame + 1 < c.t.size else 0
                self.g_frame.value = nxt  # type: ignore[misc]
            time.sleep(dt / max(float(self.g_speed.value), 0.1))

    # -- lifetime -------------------------------------------------------------------
    def run_forever(self) -> None:
        while not self._stop.is_set():
            time.sleep(0.2)

    def stop(self) -> None:
        self._stop.set()
        self.server.stop()
