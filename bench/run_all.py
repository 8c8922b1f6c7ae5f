"""Rerun every benchmark, one after another, and keep each one's printed report under bench/results/.

Benchmarks run in separate processes so that one's threads, caches and memory do not
colour the next one's figures. Their output is shown as it comes (some run for half an hour)
and written to the report line by line, so an interrupted run keeps what it printed.
`bench/README.md` quotes the latest reports.
"""

from __future__ import annotations

import argparse
import collections
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

BENCH_DIR = Path(__file__).resolve().parent
ORDER = ["synth_speed", "pseudolabel_accuracy", "model_latency", "kitti_tracking", "ablations", "learned_tracking", "stream_latency",
         "service_throughput", "viewer_scene"]
STDERR_TAIL_LINES = 60


def relay(source: IO[str], console: IO[str], sink: IO[str] | None, tail: collections.deque[str] | None) -> None:
    """Copy a child's stream to our console as it comes, into the report file and/or a bounded tail."""
    for line in source:
        console.write(line)
        console.flush()
        if sink is not None:
            sink.write(line)
            sink.flush()
        if tail is not None:
            tail.append(line)


def run_benchmark(cmd: list[str], report: Path, cwd: Path = BENCH_DIR.parent) -> int:
    """Run one benchmark with its stdout streamed to the console and to `report`; progress on stderr is
    shown but kept out of the report, except its last lines when the benchmark fails."""
    tail: collections.deque[str] = collections.deque(maxlen=STDERR_TAIL_LINES)
    with report.open("w") as sink:
        proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1,
                                env={**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONUNBUFFERED": "1"})
        threads = [threading.Thread(target=relay, args=(proc.stdout, sys.stdout, sink, None)),
                   threading.Thread(target=relay, args=(proc.stderr, sys.stderr, None, tail))]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        code = proc.wait()
        if code:
            sink.write(f"\n[exit {code}; last lines of stderr]\n{''.join(tail)}")
    return code


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"benchmarks to run (default: all of {', '.join(ORDER)})")
    args = parser.parse_args()
    unknown = [name for name in args.names if name not in ORDER]
    if unknown:
        parser.error(f"no benchmark named {', '.join(unknown)} (choose from {', '.join(ORDER)})")
    results = BENCH_DIR / "results"
    results.mkdir(exist_ok=True)
    failed = []
    for name in args.names or ORDER:
        cmd = [sys.executable, str(BENCH_DIR / f"{name}.py")]
        print(f"== {name}: {' '.join(cmd)}", flush=True)
        start = time.perf_counter()
        code = run_benchmark(cmd, results / f"{name}.txt")
        print(f"== {name}: exit {code} after {time.perf_counter() - start:.0f} s", flush=True)
        if code:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
