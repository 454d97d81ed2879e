"""Progress lines: each stage's wall and CPU time, and warnings as one line each."""

from __future__ import annotations

import io
import warnings

from hazestudy.infra.progress import Progress


def test_stage_times_are_recorded_and_summarised():
    out = io.StringIO()
    p = Progress(out)
    p.stage("1/2 first")
    sum(i * i for i in range(200000))  # some CPU
    p.stage("2/2 second")
    times = p.summary()
    assert list(times) == ["1/2 first", "2/2 second"]
    assert times["1/2 first"]["cpu_s"] > 0 and times["1/2 first"]["wall_s"] > 0
    assert "stage times, wall (CPU) s: first" in out.getvalue()


def test_a_warning_is_one_line_and_its_repeats_are_counted():
    out = io.StringIO()
    p = Progress(out)
    with p.capturing_warnings(), warnings.catch_warnings():
        warnings.simplefilter("always")  # the suite turns warnings into errors; here they are the subject
        for _ in range(3):
            warnings.warn("a parameter\n  fixed for lack of information", RuntimeWarning)
    lines = [ln for ln in out.getvalue().splitlines() if "warning" in ln]
    assert len(lines) == 1 and "warning (RuntimeWarning): a parameter fixed for lack of information" in lines[0]
    assert p.warnings[0]["count"] == 3
