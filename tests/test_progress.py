"""Progress bars: written to a file (a background job's log), they leave readable lines."""

import io

import hissd.progress as progress


def test_a_bar_writes_plain_lines_with_rate_and_eta_when_not_on_a_terminal(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(progress, "LOG_EVERY_S", 0.0)
    monkeypatch.setattr(progress.sys, "stderr", log)
    with progress.progress_bar(unit="updates") as bar:
        job = bar.add_task("hissd 3m", total=4)
        for _ in range(4):
            bar.advance(job)
    lines = log.getvalue().splitlines()
    assert lines[0].startswith("hissd 3m: 1/4 updates")
    assert any("updates/s" in line and "eta" in line for line in lines[1:3])
    assert any(line.startswith("hissd 3m: 4/4 updates") and "eta" not in line for line in lines)


def test_a_disabled_bar_writes_nothing(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(progress.sys, "stderr", log)
    with progress.progress_bar(enabled=False) as bar:
        bar.advance(bar.add_task("quiet", total=2))
    assert log.getvalue() == ""


def test_rate_and_eta_come_from_the_whole_task_when_updates_are_minutes_apart(monkeypatch):
    """A learner reports every few minutes and may resume part-way: rich's 30-second rate
    estimate has nothing, so the line's rate is progress since the first update over time."""
    log, clock = io.StringIO(), [0.0]
    monkeypatch.setattr(progress.sys, "stderr", log)
    monkeypatch.setattr(progress.time, "monotonic", lambda: clock[0])
    with progress.progress_bar(unit="M steps") as bar:
        job = bar.add_task("mat 5m_vs_6m", total=10.0, completed=2.0)
        bar.update(job, completed=2.0)  # t = 0: resumed at 2 M steps
        clock[0] = 100.0
        bar.update(job, completed=4.0)  # t = 100 s: 2 M steps later
    line = log.getvalue().splitlines()[1]
    assert line.startswith("mat 5m_vs_6m: 4/10 M steps, 0.02 M steps/s")
    assert line.endswith("eta 0:05:00")


def test_a_task_counts_in_its_own_unit(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(progress, "LOG_EVERY_S", 0.0)
    monkeypatch.setattr(progress.sys, "stderr", log)
    with progress.progress_bar(unit="runs") as bar:  # a sweep: runs, and each run's updates
        bar.advance(bar.add_task("sweep", total=1))
        bar.advance(bar.add_task("  bc/seed0", total=10, unit="updates"), 5)
    lines = log.getvalue().splitlines()
    assert lines[0].startswith("sweep: 1/1 runs")
    assert any(line.startswith("  bc/seed0: 5/10 updates") for line in lines)
    assert not any("bc/seed0" in line and "runs" in line for line in lines)
