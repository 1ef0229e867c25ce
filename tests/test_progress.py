"""One progress bar (jaxdem.output.progress, over tqdm): shown on a terminal with the ETA, quiet
off a terminal and with --no-progress."""

import io

from jaxdem.output.progress import Progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal_shows_percent_counts_and_eta():
    s = Terminal()
    with Progress(200, unit="steps", desc="scene", stream=s) as p:
        p.update(50)
        p.update(200)
    text = s.getvalue()
    assert "100.0%" in text and "200/200 steps" in text and "scene" in text
    assert "<" in text  # elapsed<remaining: the ETA


def test_quiet_off_a_terminal_and_when_disabled():
    s = io.StringIO()  # a pipe or a log file
    with Progress(10, stream=s) as p:
        p.update(10)
    assert s.getvalue() == ""
    t = Terminal()
    with Progress(10, stream=t, enabled=False) as p:
        p.update(10)
    assert t.getvalue() == ""


def test_update_takes_the_running_total_and_clamps():
    s = Terminal()
    p = Progress(100, stream=s, initial=40)  # a resumed run starts where it was
    assert p.done == 40
    p.update(30)  # a rerun chunk may report an earlier total: the bar goes back
    assert p.done == 30
    p.update(500)
    assert p.done == 100
    p.close()
    p.close()  # idempotent
