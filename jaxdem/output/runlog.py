"""``log.txt``: what a run showed on stderr, kept in its output folder.

Every ``jaxdem: ...`` line a run prints (its warnings, the pour, the dt check, a thermo
line per chunk, the closing line with the flow rates) goes to ``log.txt`` in its output
folder as well, as it is printed; a ``--resume`` appends to it.  Each run that writes to
the file starts with a ``#`` line: the jaxdem version, the date and what the run does.
"""

from __future__ import annotations

import datetime
import warnings
from contextlib import contextmanager
from pathlib import Path

NAME = "log.txt"


def _header(what):
    from jaxdem.version import __version__

    now = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    return f"# jaxdem {__version__}, {now}: {what}\n"


class RunLog:
    """A ``log(msg)`` callable that shows ``msg`` with ``echo`` and appends ``jaxdem: msg``
    to ``log.txt``.  Messages before :meth:`open` (before the output folder is known) are
    kept and written when it opens.  ``note(msg)`` writes to the file only: for what the
    caller shows itself (the error a command prints)."""

    def __init__(self, echo=print):
        self.echo, self.path, self._held = echo, None, []
        self._seen: set[str] = set()

    def open(self, out_dir, append=False, what="run"):
        self.path = Path(out_dir) / NAME
        with open(self.path, "a" if append else "w") as fh:
            fh.write(_header(what) + "".join(self._held))
        self._held = []
        return self

    def _write(self, line):
        if self.path is None:
            self._held.append(line)
            return
        try:
            with open(self.path, "a") as fh:
                fh.write(line)
        except OSError:  # the log never stops a run
            pass

    def note(self, msg):
        self._write(f"jaxdem: {msg}\n")

    def __call__(self, msg):
        self.echo(msg)
        self.note(msg)

    def warning(self, msg) -> None:
        """A ``warning: ...`` line, each message once per log: a scene's checks run more
        than once (the command's, the run's, the pour's), and one the command printed
        before the run (:func:`shown`) is kept in the log but not shown again."""
        m = str(msg)
        if m in self._seen:
            return
        self._seen.add(m)
        if m in _SHOWN:
            self.note(f"warning: {m}")
        else:
            self(f"warning: {m}")

    @contextmanager
    def warnings(self):
        """Python warnings raised inside go through :meth:`warning` (shown and kept, once)."""
        with warnings.catch_warnings():
            warnings.showwarning = lambda message, category, *a, **k: self.warning(message)
            try:
                yield
            finally:
                _SHOWN.clear()


#: warnings a command printed before it started the run (cleared when the run's log closes)
_SHOWN: set[str] = set()


def shown(msg) -> None:
    """Note that ``msg`` was printed already (a command's check before the run)."""
    _SHOWN.add(str(msg))


def append(out_dir, lines):
    """Append ``lines`` (as printed, with their ``jaxdem:``) to ``out_dir/log.txt``."""
    try:
        with open(Path(out_dir) / NAME, "a") as fh:
            fh.write("".join(f"{ln}\n" for ln in lines))
    except OSError:
        pass


def write(out_dir, lines, what="run"):
    """Start ``out_dir/log.txt`` with ``lines`` (a command that logs at its end)."""
    try:
        with open(Path(out_dir) / NAME, "w") as fh:
            fh.write(_header(what) + "".join(f"{ln}\n" for ln in lines))
    except OSError:
        pass
