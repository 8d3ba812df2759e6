"""A recorder killed with SIGKILL at random moments: `recover` returns every message of every completed chunk."""

import multiprocessing
import os
import random
import signal
import subprocess
import sys
import time

import pytest
from mcap.stream_reader import StreamReader, breakup_chunk

from collect import open_recording
from collect import messages as M
from collect.recover import recover
from collect.recording import RecordingWriter

_WRITER = """
import sys
from collect.recording import RecordingWriter
from collect import messages as M
with RecordingWriter(sys.argv[1], metadata={"session": {"user_id": "U01"}}, chunk_size=8192,
                     chunk_seconds=0.05) as w:
    print("ready", flush=True)
    i = 0
    while True:
        w.write("/health", "cchp.Health", M.health_message(i * 1_000_000, "cam0", "other", i, "msg %d" % i),
                i * 1_000_000)
        i += 1
"""


def _write_forever(path, ready):
    with RecordingWriter(path, metadata={"session": {"user_id": "U01"}}, chunk_size=8192, chunk_seconds=0.05) as w:
        ready.set()
        i = 0
        while True:
            w.write("/health", "cchp.Health", M.health_message(i * 1_000_000, "cam0", "other", i, f"msg {i}"),
                    i * 1_000_000)
            i += 1


def _complete_chunk_messages(path):
    """Reference (the mcap library's own reader): messages of every complete, CRC-valid chunk before the cut."""
    out = []
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=True, validate_crcs=False).records:
                if type(rec).__name__ == "Chunk":
                    out += [(r.log_time, r.data) for r in breakup_chunk(rec, validate_crc=True)
                            if type(r).__name__ == "Message"]
        except Exception:  # the cut
            pass
    return out


def _check(path, out):
    report = recover(path, out)
    assert not report.had_footer
    expected = _complete_chunk_messages(path)
    rec = open_recording(out)
    got = [(m.log_time_ns, m.data) for m in rec.messages()]
    got_raw = [(m.log_time, m.data) for _, _, m in rec.raw_messages()]
    assert set(expected) <= set(got_raw), "a message of a complete chunk was lost"
    assert report.messages_recovered == len(got) >= len(expected)
    counts = [m["count"] for _, m in got]
    assert counts == list(range(len(counts))), "recovered messages are not the written prefix"
    assert all(m == M.health_message(i * 1_000_000, "cam0", "other", i, f"msg {i}") for i, (_, m) in enumerate(got))
    assert rec.metadata["session"] == {"user_id": "U01"}
    return len(expected)


def test_sigkill_at_random_moments_loses_only_the_open_chunk(tmp_path):
    ctx = multiprocessing.get_context("fork")
    rng = random.Random(1234)
    n_complete = []
    for trial in range(20):
        path = str(tmp_path / f"kill{trial}.mcap")
        ready = ctx.Event()
        proc = ctx.Process(target=_write_forever, args=(path, ready), daemon=True)
        proc.start()
        assert ready.wait(20)
        time.sleep(rng.uniform(0.0, 0.15))
        os.kill(proc.pid, signal.SIGKILL)
        proc.join(10)
        assert proc.exitcode == -signal.SIGKILL
        n_complete.append(_check(path, str(tmp_path / f"fixed{trial}.mcap")))
    assert sum(n > 0 for n in n_complete) >= 15, n_complete


@pytest.mark.slow
def test_sigkill_real_interpreter_many_trials(tmp_path):
    rng = random.Random(99)
    for trial in range(40):
        path = str(tmp_path / f"k{trial}.mcap")
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, path], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(rng.uniform(0.0, 0.5))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        _check(path, str(tmp_path / f"f{trial}.mcap"))
