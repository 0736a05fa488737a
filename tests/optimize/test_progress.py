"""Log-mode progress: a line at least every heartbeat with the count, the best so far and an ETA;
an interrupted phase says so and is never reported done."""
from __future__ import annotations

import io
import time

from gainbench.optimize.progress import Lines, eta_text


def test_eta_is_the_time_left_at_the_current_pace():
    assert eta_text(25, 100, 10.0) == "ETA 30 s"
    assert eta_text(10, 100, 20.0) == "ETA 3 min 0 s"
    assert eta_text(0, 100, 5.0) == "" and eta_text(5, None, 5.0) == "" and eta_text(100, 100, 5.0) == ""


def test_a_silent_phase_still_writes_a_line_every_heartbeat():
    out = io.StringIO()
    lines = Lines(out, heartbeat=0.05)
    lines.phase("search", 100)
    lines.advance(25)
    lines.status("best so far linear_pd 0.8949")
    time.sleep(1.3)  # the timer wakes at most every heartbeat (and at least every second)
    lines.close()
    text = out.getvalue().splitlines()
    beats = [line for line in text if line.startswith("[search] 25/100 evaluations")]
    assert beats and "best so far linear_pd 0.8949" in beats[0] and "ETA" in beats[0], text
    assert text[-1].startswith("[search] done: 25 evaluations")


def test_a_phase_with_no_count_yet_says_it_is_running():
    out = io.StringIO()
    lines = Lines(out, heartbeat=0.05)
    lines.phase("start-up")
    time.sleep(1.2)
    lines.close()
    assert any(line.startswith("[start-up] running") for line in out.getvalue().splitlines()), out.getvalue()


def test_an_interrupted_phase_says_how_far_it_got_and_is_not_done():
    out = io.StringIO()
    lines = Lines(out, heartbeat=0)
    lines.phase("search", 9000)
    lines.advance(1440)
    lines.interrupted()
    lines.close()
    text = out.getvalue()
    assert "[search] interrupted after 1440 evaluations" in text and "done" not in text, text
