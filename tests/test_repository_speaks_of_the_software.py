"""The repository describes the software: what it does and why.  How it was developed
belongs in CHANGELOG.md alone, by version.

The checker scans every tracked text file (``git ls-files``; without git, the tree
minus .git, .venv, site and build) except CHANGELOG.md and binary files, and reports
file:line for each line that matches one of the patterns of development history below.
Spaces inside the patterns are written ``[ ]`` so that this file does not match itself.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# a hex run of 7-40 characters with at least one digit and one letter a-f (a commit
# hash); plain numbers ("from 1000000") and words ("at deadbeef" has no digit) pass
_HEX = r"(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}"

#: Patterns of development history (case-insensitive).  Each is written so that the
#: software's own vocabulary passes: "round(duration / dt)", "issue a warning",
#: "the test session" (pytest's scope), SHA-256 cache keys, hex colours ("#1f77b4").
PATTERNS = [
    r"\brounds?[ ]#?[0-9]+\b",                                  # work rounds
    r"\bissues?[ ]#?[0-9]+\b",                                  # tracker numbers in prose
    r"\bbefore[ ]issue\b",
    r"\b(this|previous|last|earlier|next|prior)[ ]session\b",
    r"\bsessions?[ ](before|ago)\b",
    r"\b(no[ ])?(device|gpu|machine)[ ](was[ ])?lent\b",
    r"\bold[ ]homes?\b",
    r"\bbeing[ ]rewritten[ ]elsewhere\b",
    r"\b(at|commit|since|from|until|before|after)[ ]" + _HEX + r"\b",  # commit hashes
    r"\b(until|since|before|after)[ ]20[0-9]{2}-[0-9]{2}-[0-9]{2}\b",  # dated changes
    r"\b(it|they)[ ]used[ ]to\b",                              # history told as such
    r"\bwe[ ]tried\b",
    r"\bthe[ ]issue's\b",                                      # a task's text, not the code's
]
_RX = [re.compile(p, re.IGNORECASE) for p in PATTERNS]

SKIP_NAMES = {"CHANGELOG.md"}
SKIP_DIRS = {".git", ".venv", "site", "build", "__pycache__", ".pytest_cache"}


def tracked_files(root: Path = ROOT) -> list[Path]:
    """The repository's tracked files (git ls-files), or its tree without git."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True).stdout
        return [root / p for p in out.decode().split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        return [p for p in root.rglob("*")
                if p.is_file() and not SKIP_DIRS.intersection(p.relative_to(root).parts)]


def _text(path: Path) -> str | None:
    """The file's text, or None for a binary (NUL byte or not UTF-8) or missing file."""
    try:
        data = path.read_bytes()
    except OSError:  # listed by git but deleted in the work tree
        return None
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def history_hits(paths, root: Path = ROOT) -> list[str]:
    """``file:line: text`` for every line of ``paths`` matching one of PATTERNS."""
    hits = []
    for path in paths:
        path = Path(path)
        if path.name in SKIP_NAMES:
            continue
        text = _text(path)
        if text is None:
            continue
        try:
            name = path.relative_to(root).as_posix()
        except ValueError:
            name = str(path)
        for n, line in enumerate(text.splitlines(), 1):
            if any(rx.search(line) for rx in _RX):
                hits.append(f"{name}:{n}: {line.strip()[:160]}")
    return hits


def test_no_tracked_file_speaks_of_development_history():
    hits = history_hits(tracked_files())
    assert not hits, "development history outside CHANGELOG.md (say what the code does and why):\n" + "\n".join(hits)


def test_checker_catches_planted_lines_and_passes_the_software_vocabulary(tmp_path):
    sp = " "
    planted = [
        "dt = 8e-4  # 5e-4" + sp + "before" + sp + "issue" + sp + "16",
        "measured in" + sp + "round" + sp + "7 on the bench",
        "as the" + sp + "previous" + sp + "session found",
        "no GPU" + sp + "was" + sp + "lent, so CPU only",
        "moved from its" + sp + "old" + sp + "home",
        "side by side at" + sp + "b4fe668",
        "see" + sp + "Issue" + sp + "#42",
        "Until" + sp + "2026-12-17 each seed poured its own state",
        "springs (they" + sp + "used" + sp + "to be dropped)",
        "1e-3 relative (the" + sp + "issue's figure)",
    ]
    clean = [
        "n_steps = round(duration / dt)",
        "warn(msg) issues a ConfigWarning; the reader may issue a warning",
        "one XLA compilation cache for the test session (pytest's scope)",
        'key = "sha256:9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08"',
        'colour "#1f77b4", 1000000 steps from 1000000 to 2000000',
        "the table rounds U to whole diameters; grains placed earlier in this step",
        "MuJoCo MJX: github.com/google-deepmind/mujoco/issues/2306",
    ]
    f = tmp_path / "notes.md"
    f.write_text("\n".join(planted + clean) + "\n")
    (tmp_path / "CHANGELOG.md").write_text(planted[0] + "\n")
    (tmp_path / "figure.png").write_bytes(b"\x89PNG\0" + planted[0].encode())
    hits = history_hits(sorted(tmp_path.iterdir()), root=tmp_path)
    assert [h.split(":", 2)[:2] for h in hits] == [["notes.md", str(i)] for i in range(1, len(planted) + 1)], hits
