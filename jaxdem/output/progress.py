"""One progress bar for every long job (``jaxdem run``, ``sweep``, ``critical``).

A thin layer over tqdm: one bar on stderr, with elapsed time and ETA, advanced once per
chunk.  It is quiet with ``enabled=False`` (``--no-progress``) and when stderr is not a
terminal (tqdm's ``disable=None``), so logs and CI output stay clean.
"""

from __future__ import annotations

import sys

from tqdm.auto import tqdm


class Progress:
    """A progress bar over ``total`` units (steps, points, grain-time).

    ``update(done)`` takes the running total, not an increment, so a caller that
    resumes or reruns a chunk after a reallocation simply reports where it is.
    Usable as a context manager; ``close()`` is idempotent."""

    def __init__(self, total, *, unit="steps", desc=None, enabled=True, stream=None, initial=0):
        self.total = max(int(total), 1)
        self.done = int(initial)
        self.bar = tqdm(
            total=self.total, initial=self.done, unit=unit, desc=f"{desc}: " if desc else "", file=stream or sys.stderr,
            disable=None if enabled else True, dynamic_ncols=True, smoothing=0.1,
            bar_format="{desc}{percentage:5.1f}%|{bar}| {n_fmt}/{total_fmt} {unit} [{elapsed}<{remaining}{postfix}]",
        )

    @property
    def active(self) -> bool:
        return not self.bar.disable

    def update(self, done, note=None):
        """Move the bar to ``done`` (clamped to [0, total]); ``note`` goes after it."""
        done = min(max(int(done), 0), self.total)
        if note is not None and self.active:
            self.bar.set_postfix_str(str(note), refresh=False)
        if done != self.done:
            self.bar.update(done - self.done)
            self.done = done

    def write(self, msg):
        """Print a line without breaking the bar."""
        self.bar.write(str(msg), file=sys.stderr)

    def pause(self):
        """A context in which lines printed to stderr (a log line) do not break the bar."""
        return self.bar.external_write_mode(file=sys.stderr)

    def close(self):
        self.bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
