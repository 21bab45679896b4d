"""A tqdm-style progress line on stderr, without tqdm."""

import sys
import time

_WIDTH = 24
# Off a terminal (a log, CI, a notebook): a line every this many seconds.
PLAIN_EVERY = 10.0
# On a terminal: redrawn at most this often.
TTY_EVERY = 0.1


def _clock(seconds):
    seconds = int(max(seconds, 0))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Bar:
    """``label: 12/40 runs |######        | 30% (1 failed) [00:03<00:07]`` on stderr.

    On a terminal the line is redrawn in place (from ``delay`` seconds on, so that a short
    call draws nothing); elsewhere a line is printed every PLAIN_EVERY seconds. ``close()``
    prints the last counts (unless ``final`` is false and nothing was shown). ``update(done,
    total, failed)`` is what the native calls and the sweep backends call.
    """

    def __init__(self, label, unit, enabled=True, stream=None, delay=0.0, final=True):
        self.label, self.unit, self.enabled = label, unit, enabled
        self.delay, self.final = delay, final
        self.stream = stream if stream is not None else sys.stderr
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self.started = time.monotonic()
        self.shown_at = None
        self.counts = (0, 0, 0)
        self.shown = None

    def line(self):
        done, total, failed = self.counts
        elapsed = time.monotonic() - self.started
        frac = min(done / total, 1.0) if total else 0.0
        fill = int(round(frac * _WIDTH))
        bar = "#" * fill + " " * (_WIDTH - fill)
        eta = _clock(elapsed / done * (total - done)) if done else "?"
        failed = f" ({failed} failed)" if failed else ""
        return f"{self.label}: {done}/{total} {self.unit} |{bar}| {frac:4.0%}{failed} [{_clock(elapsed)}<{eta}]"

    def update(self, done, total, failed=0):
        if not self.enabled:
            return
        self.counts = (int(done), int(total), int(failed))
        if not total:
            return  # not started
        now = time.monotonic()
        if self.tty:
            due = self.shown_at is None or now - self.shown_at >= TTY_EVERY or done >= total
            if now - self.started >= self.delay and due:
                self._show(now)
        elif now - (self.shown_at if self.shown_at is not None else self.started) >= PLAIN_EVERY:
            self._show(now)

    def _show(self, now):
        self.shown_at, self.shown = now, self.counts
        text = self.line()
        self.stream.write("\r" + text + "\x1b[K" if self.tty else text + "\n")
        self.stream.flush()

    def close(self):
        """The last counts, then a newline after the terminal's line."""
        if not self.enabled:
            return
        if self.shown != self.counts and self.counts[1] and (self.final or self.shown is not None):
            self._show(time.monotonic())
        if self.tty and self.shown is not None:
            self.stream.write("\n")
            self.stream.flush()
