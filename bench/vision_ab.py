"""Detector speed at a git revision against the working tree, interleaved frame by frame with the OpenCV
baseline on the bench scene (CPU time of this thread, medians), so that a shared machine's load weighs on
both alike. Usage: taskset -c 1 nice -n 19 .venv/bin/python bench/vision_ab.py REV [FRAMES]"""

import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from swarmpilot.vision import detector as new
from swarmpilot.vision.bench import bench_scene, opencv_baseline


def _load_at(rev: str):
    root = Path(__file__).resolve().parents[1]
    src = subprocess.check_output(["git", "show", f"{rev}:swarmpilot/vision/detector.py"], cwd=root)
    path = Path(tempfile.mkdtemp()) / "detector_at_rev.py"
    path.write_bytes(src)
    spec = importlib.util.spec_from_file_location("detector_at_rev", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["detector_at_rev"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def main(rev: str, frames: int) -> None:
    cv2.setNumThreads(1)
    old = _load_at(rev)
    img = bench_scene()
    full_old, full_new = old.PatternDetector(), new.PatternDetector()
    track_old, track_new = old.PatternDetector(), new.PatternDetector()
    track_old.detect(img)
    track_new.detect(img)
    fns = {f"full search {rev}": lambda: full_old.detect(img, track=False),
           "full search now": lambda: full_new.detect(img, track=False),
           f"tracking {rev}": lambda: track_old.detect(img),
           "tracking now": lambda: track_new.detect(img),
           "OpenCV baseline": lambda: opencv_baseline(img)}
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(frames):
        for name, fn in fns.items():
            t0 = time.thread_time()
            fn()
            times[name].append(time.thread_time() - t0)
    base = float(np.median(times["OpenCV baseline"]))
    for name, ts in times.items():
        m = float(np.median(ts))
        print(f"{name:<28}{m * 1e3:8.3f} ms{1.0 / m:8.0f} /s{m / base:7.2f} x baseline")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 300)
