"""A tqdm-style progress line on stderr, without tqdm."""

import sys
import time

_WIDTH = 24


def _clock(seconds):
    seconds = int(max(seconds, 0))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Bar:
    """``label: 12/40 runs |######        | 30% (1 failed) [00:03<00:07]`` on stderr.

    On a terminal the line is redrawn in place at most ten times a second; elsewhere (a log
    file, CI, a notebook) a line is printed every 10 s and once at the end. ``update(done,
    total, failed)`` is what the native calls and the sweep backends call.
    """

    def __init__(self, label, unit, enabled=True, stream=None):
        self.label, self.unit, self.enabled = label, unit, enabled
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
        frac = done / total if total else 0.0
        fill = int(round(frac * _WIDTH))
        bar = "#" * fill + " " * (_WIDTH - fill)
        left = elapsed / done * (total - done) if done else None
        eta = _clock(left) if left is not None else "?"
        failed = f" ({failed} failed)" if failed else ""
        return f"{self.label}: {done}/{total} {self.unit} |{bar}| {frac:4.0%}{failed} [{_clock(elapsed)}<{eta}]"

    def update(self, done, total, failed=0):
        if not self.enabled:
            return
        self.counts = (int(done), int(total), int(failed))
        now = time.monotonic()
        every = 0.1 if self.tty else 10.0
        if self.shown_at is None and not self.tty:
            self.shown_at = now  # the first plain line after 10 s, not at 0/N
            return
        if self.shown_at is None or now - self.shown_at >= every or (done >= total and self.tty):
            self._show(now)

    def _show(self, now):
        self.shown_at, self.shown = now, self.counts
        text = self.line()
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self):
        """The last line (a newline after the terminal's line)."""
        if not self.enabled:
            return
        if self.shown != self.counts and self.counts[1]:
            self._show(time.monotonic())
        if self.tty and self.shown is not None:
            self.stream.write("\n")
            self.stream.flush()
