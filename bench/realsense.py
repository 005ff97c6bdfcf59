"""RealSense path benchmark: perception on the simulated scan views of N seeded layouts after they went
through librealsense (a software_device, its recorder, its playback, the driver's conversion), against
perception on the simulator's own frames, and both against the simulator's truth.

Prints the views read alike, the offset between the two paths, and each path's localisation error
against truth (p50, p95, max), with the time each stage took.

Run: .venv/bin/python bench/realsense.py [--layouts 50]   (from the repository root)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lab.realsense_scans import compare, played_back, record_scans  # noqa: E402


def spread(values: list[float]) -> str:
    p50, p95 = np.percentile(np.array(values) * 1e3, [50, 95])
    return f"p50 {p50:.3f} mm, p95 {p95:.3f} mm, max {np.max(values) * 1e3:.3f} mm"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--layouts", type=int, default=50)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "scans.db3"
        start = time.monotonic()
        views = record_scans(path, args.layouts)
        recorded = time.monotonic()
        frames = played_back(path, views)
        played = time.monotonic()
        compared = compare(frames, views)
        done = time.monotonic()
    alike = sum(v.same_tokens for v in compared)
    print(
        f"{args.layouts} layouts, {len(views)} views: recorded in {recorded - start:.1f} s, "
        f"played back in {played - recorded:.1f} s, perceived in {done - played:.1f} s"
    )
    print(f"slots read alike on both paths: {alike}/{len(compared)} views")
    print(f"played back vs the simulator's own frames, per book: {spread([o for v in compared for o in v.offsets])}")
    print(f"against truth, played back: {spread([e for v in compared for e in v.errors_played])}")
    print(f"against truth, simulator's own: {spread([e for v in compared for e in v.errors_own])}")
    return 0 if alike == len(compared) else 1


if __name__ == "__main__":
    raise SystemExit(main())
