"""vsbot.progress: one line per finished item in a log, nothing when not shown; the bar only on a terminal."""

from __future__ import annotations

from vsbot import progress


def test_a_tally_prints_a_line_per_item_in_a_log_and_never_wraps_it(capsys) -> None:
    long = "x" * 300
    with progress.tally("cases", 2) as done:
        done("a: ok (1 s) - " + long)
        done("b: DIVERGED (2 s)")
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == f"[1/2] a: ok (1 s) - {long}\n[2/2] b: DIVERGED (2 s)\n"


def test_a_tally_not_shown_prints_nothing(capsys) -> None:
    with progress.tally("runs", 1, shown=False) as done:
        done("run 0: ok")
    assert capsys.readouterr().err == ""


def test_a_bar_not_shown_gives_no_callback(capsys) -> None:
    with progress.bar("upload", shown=False) as update:
        assert update is None
    with progress.bar("upload", shown=True) as update:  # not a terminal: the bar draws nothing
        update(1, 2)
    assert capsys.readouterr().err == ""
