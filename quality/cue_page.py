"""The cue page of ``cchp context new-user --live``: the cue display plus the sitting's progress, the
verdicts of the clips so far and the time left (a viser page on 127.0.0.1 by default).

It is :class:`collect.cue_display.CueDisplay` (the box performing the cued motion, the cue, its countdown)
with, below it: the time left of the five-minute budget, the counts of clips kept / to redo / waiting, and
one row per cue of the protocol with its latest verdict (kept, redo, waiting for its second clip,
rejected) and why. Redo cues say which cue they redo. All methods may be called from any thread.
"""

from __future__ import annotations

import html
from collections.abc import Callable, Sequence

from collect.cue_display import CueDisplay, ScheduledCue
from collect.protocol import Protocol

#: verdict -> (colour, what it says on the page)
VERDICT_STYLE = {"kept": ("#2e7d32", "kept"), "redo": ("#c62828", "redo"), "waiting": ("#616161", "waiting"),
                 "rejected": ("#6a1b9a", "rejected"), "pending": ("#9e9e9e", "to come"),
                 "cut": ("#ef6c00", "cut short")}


def clock_text(seconds: float) -> str:
    """``m:ss`` of a duration in seconds (negative counts as 0)."""
    s = max(int(round(seconds)), 0)
    return f"{s // 60}:{s % 60:02d}"


class NewUserPage(CueDisplay):
    """The cue page of the one-sitting flow (context manager, as :class:`CueDisplay`).

    ``redo_of(session_cue_index)`` gives the protocol cue a redo cue repeats (None for a protocol cue);
    ``n_cues()`` the cues of the session so far (protocol and redos), for the progress bar;
    ``time_left(t_ns)`` the seconds of budget left at capture time ``t_ns``.
    """

    def __init__(self, protocol: Protocol, host: str = "127.0.0.1", port: int = 8090,
                 redo_of: Callable[[int], int | None] = lambda i: None, n_cues: Callable[[], int] | None = None,
                 time_left: Callable[[int], float | None] = lambda t: None) -> None:
        super().__init__(protocol, host, port)
        self._redo_of, self._n_cues, self._time_left = redo_of, n_cues or (lambda: len(protocol.cues)), time_left
        self._done = 0
        self._last_left: int | None = None

    def __enter__(self) -> "NewUserPage":
        super().__enter__()
        assert self._server is not None
        g = self._server.gui
        self._left = g.add_markdown("**time left:** -")
        self._counts = g.add_markdown("")
        self._table = g.add_html(self.table_html([]))
        return self

    def cue_text(self, ev: ScheduledCue) -> str:
        text = super().cue_text(ev)
        orig = self._redo_of(ev.cue.index)
        return text if orig is None else f"{text}  \n**redo of cue {orig + 1}**"

    def done_fraction(self, ev: ScheduledCue) -> float:
        if ev.event == "end":
            self._done += 1
        return min(self._done / max(self._n_cues(), 1), 1.0)

    def update(self, t_ns: int) -> None:
        super().update(t_ns)
        left = self._time_left(t_ns)
        if self._server is None or left is None or int(left) == self._last_left:
            return
        self._last_left = int(left)
        self._left.content = f"**time left:** {clock_text(left)}"

    def show_clips(self, rows: Sequence[dict], counts: dict) -> None:
        """The verdict table (``rows``: dicts with cue, label, attempts, verdict, reason) and the counts."""
        if self._server is None:
            return
        self._counts.content = "  ·  ".join(f"**{k.replace('_', ' ')}** {v}" for k, v in counts.items())
        self._table.content = self.table_html(rows)

    def show_end(self, text: str) -> None:
        """The last word of the sitting (what was written), in place of the cue."""
        if self._server is not None:
            self._label.content = f"## done  \n{text}"
            self._count.content = ""

    @staticmethod
    def table_html(rows: Sequence[dict]) -> str:
        """An HTML table of the clips' verdicts (escaped)."""
        head = ("<table style='font-size:12px;border-collapse:collapse;width:100%'><tr>"
                "<th align=left>cue</th><th align=left>motion</th><th>tries</th><th align=left>verdict</th></tr>")
        body = []
        for r in rows:
            colour, word = VERDICT_STYLE.get(r["verdict"], ("#000", r["verdict"]))
            why = html.escape(str(r.get("reason", "")))
            body.append(f"<tr title='{why}'><td>{int(r['cue']) + 1}</td><td><code>{html.escape(r['label'])}</code></td>"
                        f"<td align=center>{int(r['attempts'])}</td>"
                        f"<td style='color:{colour};font-weight:600'>{word}</td></tr>")
        return head + "".join(body) + "</table>"
