"""Rerun every benchmark, one after another, and keep each one's printed report under bench/results/.

Benchmarks run in separate processes so that one's threads, caches and memory do not
colour the next one's figures. `bench/README.md` quotes the latest reports.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
ORDER = ["synth_speed", "pseudolabel_accuracy", "model_latency", "kitti_tracking", "ablations", "learned_tracking", "stream_latency",
         "service_throughput", "viewer_scene"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default: all of {', '.join(ORDER)})")
    args = parser.parse_args()
    results = BENCH_DIR / "results"
    results.mkdir(exist_ok=True)
    failed = []
    for name in args.names or ORDER:
        script = BENCH_DIR / f"{name}.py"
        cmd = [sys.executable, str(script)]
        print(f"== {name}: {' '.join(cmd)}", flush=True)
        start = time.perf_counter()
        proc = subprocess.run(cmd, cwd=BENCH_DIR.parent, capture_output=True, text=True, check=False,
                              env={**os.environ, "HF_HUB_OFFLINE": "1"})
        report = proc.stdout + (f"\n[stderr]\n{proc.stderr[-4000:]}" if proc.returncode else "")
        (results / f"{name}.txt").write_text(report)
        print(report, flush=True)
        print(f"== {name}: exit {proc.returncode} after {time.perf_counter() - start:.0f} s", flush=True)
        if proc.returncode:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
