"""A detector process per camera, fed as frames arrive: two cameras detect on two cores at once.

:class:`DetectorPool` is a :class:`HandDetector` around one worker process per camera, each running its
own detector (:func:`make_detector`: the MediaPipe backend with its own tracker) on that
camera's frames in order. The recorder :meth:`DetectorPool.submit`\\ s each frame when it arrives (the
camera's reader thread), so the detection runs while the recorder handles the other camera's frame, and
asks for the keypoints with :meth:`detect` when it pairs the frame: a pair waits for the slower camera, not
for the sum.

A camera's worker holds at most ``max_pending`` frames (the one it is on and the next). For a live camera
or a real-time replay (``block=False``) a frame that it cannot take in time is **dropped**: a worker that
is full drops it, and when the slower worker needs more than 1.15 frame periods a frame, both cameras keep
only every k-th pair, the same pairs, so that the pairs detected have both views (a hand is triangulated
only from two). A live frame whose keypoints are not back ``live_timeout_s`` (0.08 s) after it arrived is dropped
too, so the pairing, and a live session's stall watchdog (0.1 s), never wait on a detector. A dropped
frame's keypoints are missing (a gap) and it is counted (:meth:`pop_drops`: the recorder writes them as ``drop`` health
events of source ``{cam}.detector``). The frame itself still goes to the pairing, so the two streams keep
their sync and the box is still tracked in it. A file read as fast as possible submits with ``block=True``
and loses nothing. :meth:`stats` gives each camera's detection rate (frames/s over the last 30 done) and
drops so far.
"""

from __future__ import annotations

import collections
import queue
import threading
import time

import numpy as np

from cchp.core.errors import DataError
from collect.detectors.base import DetectorError, DetectorUnavailable, HandDetector, Keypoints2D

_DROPPED = "dropped"
#: how much lower a detector process's CPU priority is than the recorder's (os.nice)
NICE = 5


def make_detector(spec: str, hand: str, num_hands: int = 1) -> HandDetector:
    """The detector a worker runs: ``spec`` 'mediapipe[:lite|full]'."""
    kind, _, model = spec.partition(":")
    if kind != "mediapipe":
        raise DataError(f"a detector process runs the built-in detector (mediapipe[:lite|full]), not {spec!r}")
    from collect.detectors.mediapipe import MediaPipeDetector

    return MediaPipeDetector(model or "lite", hand=hand, num_hands=num_hands)


def _serve(spec: str, hand: str, cam: str, conn, num_hands: int = 1) -> None:
    """A worker: ("frame", index, t_ns, image) in, ("kp", index, uv, conf, error) out; None ends it."""
    import os

    try:  # under contention the recorder and the live loop go first; a detector drops frames instead
        os.nice(NICE)
    except (AttributeError, OSError):
        pass
    try:
        det = make_detector(spec, hand, num_hands)
    except Exception as e:  # told to the parent in one line
        conn.send(("error", str(e), isinstance(e, DetectorUnavailable)))
        return
    try:  # the first frame builds the model and its CPU delegate (a few hundred ms): not on a live frame
        det.detect(cam, -1, 0, np.zeros((480, 640, 3), np.uint8))
    except Exception:  # noqa: BLE001  (a real frame will say what is wrong)
        pass
    conn.send(("ready", det.name))
    try:
        while True:
            try:
                job = conn.recv()
            except EOFError:
                break
            if job is None:
                break
            _, index, t_ns, image = job
            t0 = time.perf_counter()
            try:
                kp = det.detect(cam, index, t_ns, image)
                conn.send(("kp", index, kp.uv, kp.conf, "", time.perf_counter() - t0))
            except DetectorError as e:
                conn.send(("kp", index, None, None, str(e), time.perf_counter() - t0))
    finally:
        det.close()


class _Camera:
    def __init__(self) -> None:
        self.pending: set[int] = set()
        self.results: collections.OrderedDict = collections.OrderedDict()  # index -> (uv, conf, err) | _DROPPED
        self.done_times: collections.deque = collections.deque(maxlen=30)
        self.drops = 0
        self.unreported = 0
        self.decisions: collections.deque = collections.deque(maxlen=16)  # (t_ns, taken) of recent live frames
        self.last_t: int | None = None
        self.last_taken: int | None = None
        self.period_ns = 0.0  # frame period (moving average of capture-time steps)
        self.busy_s = 0.0  # the worker's time a frame (moving average)
        self.live: dict[int, float] = {}  # live frames in flight: index -> when submitted (monotonic s)
        self.expired: set[int] = set()  # live frames given up on (their keypoints came too late)


class DetectorPool(HandDetector):
    """One worker process per camera name in ``cams``, each running ``make_detector(spec, hand, num_hands)``."""

    def __init__(self, spec: str, cams, hand: str = "right", max_pending: int = 2, timeout_s: float = 2.0,
                 start_timeout_s: float = 60.0, num_hands: int = 1, paired: bool = True,
                 live_timeout_s: float = 0.08) -> None:
        import multiprocessing as mp

        if max_pending < 1:
            raise DataError("max_pending must be >= 1")
        self.spec, self.hand, self.max_pending, self.timeout_s = spec, hand, int(max_pending), float(timeout_s)
        self.paired = bool(paired)  # drop the same pairs in both cameras (False: each camera on its own)
        self.live_timeout_s = float(live_timeout_s)  # a live frame's keypoints, at most this long after arrival
        ctx = mp.get_context("spawn")
        self._cams = {c: _Camera() for c in cams}
        self._cond = threading.Condition()
        self._conns, self._procs, self._readers = {}, {}, []
        # frames on their way (a sender thread each)
        self._outbox: dict[str, queue.SimpleQueue] = {c: queue.SimpleQueue() for c in cams}
        self._closed = False
        for cam in self._cams:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_serve, args=(spec, hand, cam, child, num_hands), name=f"detector-{cam}", daemon=True)
            p.start()
            child.close()
            self._conns[cam], self._procs[cam] = parent, p
        self.name = "detector"
        try:
            for cam, conn in self._conns.items():
                if not conn.poll(start_timeout_s):
                    raise DataError(f"the detector process of {cam} did not start within {start_timeout_s:.0f} s")
                msg = conn.recv()
                if msg[0] == "error":
                    raise (DetectorUnavailable if msg[2] else DataError)(msg[1])
                self.name = msg[1]
        except BaseException:
            self.close()
            raise
        for cam in self._cams:
            for target, what in ((self._collect, "results"), (self._send, "frames")):
                t = threading.Thread(target=target, args=(cam,), name=f"detector-{what}-{cam}", daemon=True)
                t.start()
                self._readers.append(t)

    def _send(self, cam: str) -> None:
        """Camera ``cam``'s frames to its worker (a pipe write waits for the worker to read: not in submit)."""
        conn, box = self._conns[cam], self._outbox[cam]
        while True:
            job = box.get()
            try:
                conn.send(job)
            except (OSError, ValueError):
                with self._cond:
                    self._closed = True
                    self._cond.notify_all()
                return
            if job is None:
                return

    def _collect(self, cam: str) -> None:
        conn, st = self._conns[cam], self._cams[cam]
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                with self._cond:
                    self._closed = self._closed or not self._procs[cam].is_alive()
                    self._cond.notify_all()
                return
            if msg[0] != "kp":
                continue
            _, index, uv, conf, err, busy = msg
            with self._cond:
                st.busy_s = busy if st.busy_s == 0 else 0.8 * st.busy_s + 0.2 * busy
                st.pending.discard(index)
                st.done_times.append(time.monotonic())
                if index in st.expired:  # too late: the recorder went on without it
                    st.expired.discard(index)
                    self._cond.notify_all()
                    continue
                st.results[index] = (uv, conf, err)
                while len(st.results) > 256:  # frames the recorder never asked for (dropped by its queue)
                    st.results.popitem(last=False)
                self._cond.notify_all()

    def _take_live(self, cam: str, st: _Camera, t_ns: int) -> bool:
        """Whether a live frame of ``cam`` at ``t_ns`` goes to its worker (under the lock).

        Both cameras drop the same pairs: a frame follows the decision already taken for the other camera's
        frame of the same pair (within half a period); otherwise, when the slower worker takes longer than a
        frame period, only every k-th pair is taken (k = its time a frame over the period, rounded up), so
        the pairs that are detected have both views. A worker still full drops the frame anyway."""
        if st.last_t is not None and 0 < t_ns - st.last_t < 5 * (st.period_ns or 1e9):
            step = t_ns - st.last_t
            st.period_ns = step if st.period_ns == 0 else 0.9 * st.period_ns + 0.1 * step
        st.last_t = t_ns
        period = st.period_ns or 33_333_333.0
        partner = None
        for name, other in self._cams.items():
            if name != cam:
                partner = next((taken for t, taken in reversed(other.decisions) if abs(t - t_ns) <= period / 2),
                               partner)
        if not self.paired:
            partner = True
        if partner is None:  # a stride only once the slower worker is clearly slower than the frames
            k = max(1, int(np.ceil(max(o.busy_s for o in self._cams.values()) * 1e9 / (1.15 * period))))
            partner = st.last_taken is None or t_ns - st.last_taken >= (k - 0.5) * period
        take = bool(partner) and len(st.pending) < self.max_pending
        st.decisions.append((t_ns, take))
        if take:
            st.last_taken = t_ns
        return take

    def submit(self, cam: str, index: int, t_ns: int, image: np.ndarray | None, block: bool = False) -> bool:
        """Hand camera ``cam``'s frame to its worker; False (the frame counted as dropped, its keypoints
        missing) when it cannot be taken in time and ``block`` is False (a live camera: see
        :meth:`_take_live`); with ``block`` (a file read as fast as possible), wait for room instead."""
        st = self._cams[cam]
        with self._cond:
            if index in st.pending or index in st.results:
                return True
            if not block and not self._take_live(cam, st, int(t_ns)):
                st.results[index] = _DROPPED
                st.drops += 1
                st.unreported += 1
                return False
            deadline = time.monotonic() + self.timeout_s
            while len(st.pending) >= self.max_pending:
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    st.results[index] = _DROPPED
                    st.drops += 1
                    st.unreported += 1
                    return False
                self._cond.wait(left)
            if self._closed:
                raise DetectorError(f"the detector process of {cam} is gone")
            st.pending.add(index)
            if not block:
                st.live[index] = time.monotonic()
        self._outbox[cam].put(("frame", int(index), int(t_ns), image))
        return True

    def detect(self, cam, index, t_ns, image=None) -> Keypoints2D:
        if cam not in self._cams:
            raise DetectorError(f"no detector process for camera {cam}")
        st = self._cams[cam]
        self.submit(cam, index, t_ns, image, block=True)
        with self._cond:
            since = st.live.pop(index, None)
            deadline = time.monotonic() + self.timeout_s if since is None else since + self.live_timeout_s
            while index not in st.results:
                left = deadline - time.monotonic()
                if since is not None and left <= 0 and index in st.pending:  # a live frame: not in time
                    st.expired.add(index)
                    st.drops += 1
                    st.unreported += 1
                    return Keypoints2D.missing()
                if left <= 0 or (self._closed and index in st.pending):
                    st.pending.discard(index)
                    raise DetectorError(f"the detector of {cam} gave no keypoints for frame {index} within "
                                        f"{self.timeout_s:.1f} s")
                self._cond.wait(left)
            got = st.results.pop(index)
        if got == _DROPPED:
            return Keypoints2D.missing()
        uv, conf, err = got
        if uv is None:
            raise DetectorError(err)
        return Keypoints2D(uv, conf)

    def pop_drops(self) -> dict[str, int]:
        """Frames dropped per camera since the last call (only cameras with drops)."""
        with self._cond:
            out = {c: st.unreported for c, st in self._cams.items() if st.unreported}
            for st in self._cams.values():
                st.unreported = 0
        return out

    def stats(self) -> dict[str, dict]:
        """``{cam: {"rate_hz": detections a second over the last 30, "drops": frames dropped so far}}``."""
        now = time.monotonic()
        out = {}
        with self._cond:
            for c, st in self._cams.items():
                d = st.done_times
                rate = (len(d) - 1) / (d[-1] - d[0]) if len(d) > 1 and d[-1] > d[0] and now - d[-1] < 2.0 else 0.0
                out[c] = {"rate_hz": round(rate, 2), "drops": st.drops}
        return out

    def close(self) -> None:
        for box in self._outbox.values():
            box.put(None)
        for p in self._procs.values():
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
        for conn in self._conns.values():
            conn.close()
        with self._cond:
            self._closed = True
            self._cond.notify_all()
