"""Progress: bars on a terminal, a few lines in a log."""

import logging
import subprocess
import sys
from pathlib import Path

from sapi_sumo.progress import mode, progress

REPO = Path(__file__).resolve().parent.parent


def test_a_loop_logs_one_line_when_not_on_a_terminal(monkeypatch, caplog):
    monkeypatch.setenv("SAPI_SUMO_PROGRESS", "lines")
    with caplog.at_level(logging.INFO, logger="sapi_sumo.progress"):
        total = sum(progress(range(5000), "count", unit="item"))
    assert total == sum(range(5000))
    assert [r.getMessage() for r in caplog.records][-1].startswith("count: done, 5000/5000 item")
    assert len(caplog.records) == 1


def test_an_inner_loop_stays_silent_in_a_log(monkeypatch, caplog):
    monkeypatch.setenv("SAPI_SUMO_PROGRESS", "lines")
    with caplog.at_level(logging.INFO, logger="sapi_sumo.progress"):
        list(progress(range(10), "validate", leave=False))
    assert not caplog.records


def test_mode_follows_the_terminal_unless_told(monkeypatch):
    monkeypatch.delenv("SAPI_SUMO_PROGRESS", raising=False)
    assert mode() == ("bar" if sys.stderr.isatty() else "lines")
    monkeypatch.setenv("SAPI_SUMO_PROGRESS", "bar")
    assert mode() == "bar"


def test_a_command_writes_no_bar_into_a_log_file(tmp_path):
    log = tmp_path / "log.txt"
    with log.open("w") as fh:
        subprocess.run(
            [sys.executable, "-m", "sapi_sumo", "simulate", "--scenario", "t_priority",
             "--density", "low", "--runs", "3", "--duration-s", "5", "--out",
             str(tmp_path / "tracks"), "--workers", "1"],
            cwd=REPO, stdout=fh, stderr=subprocess.STDOUT, check=True,
        )  # fmt: skip
    text = log.read_text()
    assert "\r" not in text and "it/s" not in text
    assert "simulate: done, 3/3 run" in text
    assert len(text.splitlines()) < 15
