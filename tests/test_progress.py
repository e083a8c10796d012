"""Progress of long loops without a terminal (symlit.progress): lines in a log."""

from __future__ import annotations

import io

import pytest

from symlit.progress import ProgressLog, with_progress


def test_a_log_line_says_how_far_how_long_and_how_much_is_left():
    log = ProgressLog("Rendering 40 frames", total=10)
    assert log.line(0.0) == "Rendering 40 frames: 0/10 (0%), 0:00 elapsed"
    log.done = 4
    assert log.line(80.0) == "Rendering 40 frames: 4/10 (40%), 1:20 elapsed, about 2:00 left"
    log.done = 10
    assert log.line(3725.0) == "Rendering 40 frames: 10/10 (100%), 1:02:05 elapsed"
    assert ProgressLog("Indexing", total=None).line(5.0) == "Indexing: 0 done, 0:05 elapsed"


def test_lines_come_at_most_once_an_interval_and_at_the_last_step():
    often, seldom = io.StringIO(), io.StringIO()
    every_step = ProgressLog("work", total=3, interval=0.0, stream=often)
    at_the_end = ProgressLog("work", total=3, interval=3600.0, stream=seldom)
    for _ in range(3):
        every_step.step()
        at_the_end.step()
    assert [line.split(",")[0] for line in often.getvalue().splitlines()] == [
        "work: 1/3 (33%)",
        "work: 2/3 (67%)",
        "work: 3/3 (100%)",
    ]
    assert seldom.getvalue().splitlines()[0].startswith("work: 3/3 (100%)")
    assert len(seldom.getvalue().splitlines()) == 1


def test_with_progress_yields_every_item_and_logs_without_a_terminal(capsys):
    items = list(range(5))
    assert list(with_progress(iter(items), "Predicting", total=5)) == items
    assert "Predicting: 5/5 (100%)" in capsys.readouterr().err
    assert list(with_progress(items, "Predicting", enabled=False)) == items
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("count", [0, 7])
def test_with_progress_takes_the_total_from_a_sized_loop(capsys, count):
    assert len(list(with_progress(range(count), "Indexing frames"))) == count
    err = capsys.readouterr().err
    assert (f"Indexing frames: {count}/{count} (100%)" in err) == (count > 0)
