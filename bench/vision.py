"""Benchmark of the pattern detector: speed against a plain OpenCV baseline, accuracy versus distance."""

import argparse
import sys

from swarmpilot.vision.bench import report

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=300, help="frames per timing (median)")
    ap.add_argument("--samples", type=int, default=16, help="rendered images per distance")
    a = ap.parse_args()
    sys.exit(0 if report(a.frames, a.samples) else 1)
