"""`make bench`'s runner: a benchmark's report is written as it prints, not only when it ends."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


_SPEC = importlib.util.spec_from_file_location("run_all", ROOT / "bench" / "run_all.py")
run_all = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(run_all)


def child(tmp_path: Path, exit_code: int) -> list[str]:
    """A benchmark that prints a line, reports progress on stderr, then waits for the test's go-ahead."""
    go = tmp_path / "go"
    script = (f"import sys, time, pathlib\nprint('first figure')\nprint('progress 1/2', file=sys.stderr)\n"
              f"go = pathlib.Path({str(go)!r})\nend = time.time() + 30\n"
              f"while not go.exists() and time.time() < end: time.sleep(0.05)\n"
              f"print('second figure')\nprint('progress 2/2', file=sys.stderr)\nsys.exit({exit_code})\n")
    return [sys.executable, "-c", script]


def test_report_is_written_while_the_benchmark_runs(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    report = tmp_path / "bench.txt"
    codes: list[int] = []
    thread = threading.Thread(target=lambda: codes.append(run_all.run_benchmark(child(tmp_path, 0), report, tmp_path)))
    thread.start()
    end = time.time() + 20
    while time.time() < end and "first figure" not in (report.read_text() if report.exists() else ""):
        time.sleep(0.05)
    seen_midway = report.read_text()
    (tmp_path / "go").touch()
    thread.join(30)
    assert seen_midway == "first figure\n", "the report holds the first line before the benchmark ends"
    assert codes == [0]
    assert report.read_text() == "first figure\nsecond figure\n", "progress on stderr stays out of a passing report"
    out, err = capfd.readouterr()
    assert "first figure" in out and "second figure" in out
    assert "progress 1/2" in err and "progress 2/2" in err


def test_failing_benchmark_keeps_its_stderr_tail(tmp_path: Path) -> None:
    (tmp_path / "go").touch()
    report = tmp_path / "bench.txt"
    assert run_all.run_benchmark(child(tmp_path, 3), report, tmp_path) == 3
    text = report.read_text()
    assert text.startswith("first figure\nsecond figure\n")
    assert "[exit 3; last lines of stderr]\nprogress 1/2\nprogress 2/2\n" in text


def test_unknown_benchmark_name_is_refused() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "run_all.py"), "synth_sped"], capture_output=True,
                          text=True, check=False)
    assert proc.returncode == 2
    assert "no benchmark named synth_sped" in proc.stderr
