"""Progress bars only on a terminal, none with --quiet."""

from __future__ import annotations

import io

from genanalysis import progress


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bars_are_drawn_on_a_terminal_only_and_never_when_quiet(monkeypatch):
    pipe, term = io.StringIO(), _Terminal()
    list(progress.tqdm(range(3), desc="x", file=pipe))
    assert pipe.getvalue() == ""  # a pipe or a log file: no carriage-return noise
    list(progress.tqdm(range(3), desc="x", file=term))
    assert "x: 100%" in term.getvalue()
    list(progress.tqdm(range(3), desc="y", file=term, disable=True))
    assert "y:" not in term.getvalue()  # what a caller disables stays disabled
    monkeypatch.setattr(progress, "QUIET", True)
    list(progress.tqdm(range(3), desc="z", file=term))
    assert "z:" not in term.getvalue()
