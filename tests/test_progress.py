"""The one progress protocol (issue 22 item 4, nmpnn_design.core.progress): every long computation takes None / False
(silent), True (tqdm bars) or a callable progress(stage, done, total), through one adapter."""

import io

import pytest

from nmpnn_design.core.errors import InputError
from nmpnn_design.core.progress import Reporter


def test_a_callable_gets_stage_done_and_total_as_floats():
    events = []
    report = Reporter(lambda *event: events.append(event))
    assert report
    report("basins", 3, 9)
    report("Assumption 2: sign of db/du")
    assert events == [("basins", 3.0, 9.0), ("Assumption 2: sign of db/du", 0.0, 0.0)]
    assert all(isinstance(x, float) for _, *numbers in events for x in numbers)


def test_silent_values_report_nothing_and_anything_else_is_refused_naming_the_parameter():
    for value in (None, False):
        report = Reporter(value)
        assert not report
        report("basins", 1, 2)                      # nothing to call, nothing drawn
    for value in ("yes", 1, object()):
        with pytest.raises(InputError, match="progress"):
            Reporter(value)
    with pytest.raises(InputError, match="tune_progress"):
        Reporter("loud", name="tune_progress")


def test_a_part_maps_a_sub_computation_onto_a_share_of_the_stage():
    """design_internal hands certify_isps reporter.part("Section 3: ", 0.2, 0.8): the search's fraction f is
    0.2 + 0.8 f of Section 3, under the stage's prefix."""
    events = []
    sub = Reporter(lambda *event: events.append(event)).part("Section 3: ", 0.2, 0.8)
    sub("ISPS certificate: candidate 1", 0.0, 1.0)
    sub("ISPS certificate: candidate 2", 5.0, 10.0)
    sub("ISPS certificate: done", 1.0, 1.0)
    assert events == [("Section 3: ISPS certificate: candidate 1", 0.2, 1.0),
                      ("Section 3: ISPS certificate: candidate 2", pytest.approx(0.6), 1.0),
                      ("Section 3: ISPS certificate: done", 1.0, 1.0)]


def test_true_draws_one_bar_per_part_and_a_line_for_a_stage_without_a_measure(monkeypatch):
    stream = io.StringIO()
    monkeypatch.setattr("sys.stderr", stream)
    report = Reporter(True, unit="run")             # the stream is bound when the reporter is made
    report("Assumption 3: contraction (23)")
    report("basins", 2, 4)
    report("basins", 4, 4)                          # done: the bar closes
    report("basins", 4, 4)                          # done again (sweep's last batch): no second bar
    report("closed loop: evidence run 1/2", 0, 2)
    report.close()
    text = stream.getvalue()
    assert "[Assumption 3: contraction (23)]\n" in text
    assert "basins: 100%" in text and "4/4 runs" in text and text.count("basins:  50%") == 1
    assert text.count("4/4 runs") == text.count("basins: 100%")
    assert "closed loop:   0%" in text and "evidence run 1/2" in text
