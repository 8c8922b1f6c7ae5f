"""The latency benchmark runs every part it times, at a toy size: the 3DRL's training step once lacked
the camera geometry the loss reads, and the benchmark waited forever on the failed step."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(300)
def test_model_latency_runs_end_to_end_at_a_toy_size() -> None:
    cmd = [sys.executable, str(ROOT / "bench" / "model_latency.py"), "--device", "cpu", "--sizes", "96x64",
           "--repeats", "1", "--batch", "2", "--objects", "3", "--train-input", "96x64", "--match-sizes", "4"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=280, check=False,
                          env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    assert re.search(r"full P3DTrack\s+24\.45", out), out
    assert re.search(r"96x64\s+full/baseline total: \d+\.\d+", out), out
    for stage in ("det", "3drl", "assoc"):
        assert re.search(rf"^  {stage}\s+\d+\.\d+ s/step  peak\s+\d+\.\d+ GiB", out, re.MULTILINE), out
