"""`swarmpilot vision detect IMAGE --camera CAM.yaml --json OUT` and `swarmpilot vision bench`."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from swarmpilot.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vision", help="pattern detection tools (detect, bench)",
                       description="Circular-pattern detection tools.")
    vsub = p.add_subparsers(dest="vision_command", metavar="SUBCOMMAND", required=True)
    d = vsub.add_parser("detect", help="detect patterns in an image and write their positions as JSON",
                        description="Detect black-ring/white-centre patterns in IMAGE and write "
                        '{"detections": [{"u_px", "v_px", "position_m", "id"}], "time_ms"} to OUT; '
                        "u, v in raw (distorted) pixels, position_m the pattern centre in the camera frame.")
    d.add_argument("image", metavar="IMAGE", help="8-bit grayscale or colour image file OpenCV reads")
    d.add_argument("--camera", required=True, metavar="CAM.yaml", help="camera file (config/cameras/)")
    d.add_argument("--json", required=True, metavar="OUT", dest="json_out", help="output JSON file")
    d.add_argument("--pattern-diameter-m", type=float, default=None, metavar="D",
                   help="outer diameter of the pattern, m (default 0.122)")
    d.set_defaults(func=run_detect)
    b = vsub.add_parser("bench", help="detector speed vs an OpenCV baseline, and accuracy vs distance",
                        description="Speed on a 752x480 frame with three patterns (one core) against a "
                        "plain OpenCV baseline, and accuracy on rendered images from 0.5 to 5 m.")
    b.add_argument("--frames", type=int, default=300, help="frames per timing (median), default 300")
    b.add_argument("--samples", type=int, default=16, help="rendered images per distance, default 16")
    b.set_defaults(func=run_bench)


def run_detect(args: argparse.Namespace) -> int:
    import cv2

    from swarmpilot.vision.camera import PATTERN_OUTER_DIAMETER_M, load_camera
    from swarmpilot.vision.detector import PatternDetector
    from swarmpilot.vision.localization import position_in_camera

    diameter = PATTERN_OUTER_DIAMETER_M if args.pattern_diameter_m is None else args.pattern_diameter_m
    if not (math.isfinite(diameter) and 0 < diameter < 100):
        raise InputError(f"--pattern-diameter-m: must be a positive number of metres, got {diameter!r}")
    camera = load_camera(args.camera)
    path = Path(args.image)
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{path}: OpenCV cannot read this file as an image")
    if image.shape[1] != camera.width_px or image.shape[0] != camera.height_px:
        raise InputError(f"{path}: image is {image.shape[1]}x{image.shape[0]} px but the camera file says "
                         f"{camera.width_px}x{camera.height_px}")
    t0 = time.perf_counter()
    dets = PatternDetector().detect(image, track=False)
    out = []
    for det in dets:
        p = position_in_camera(det, camera, diameter)
        out.append({"u_px": round(det.u_px, 3), "v_px": round(det.v_px, 3),
                    "position_m": [round(float(x), 5) for x in p], "id": det.pattern_id})
    elapsed_ms = (time.perf_counter() - t0) * 1e3
    doc = {"detections": out, "time_ms": round(elapsed_ms, 3)}
    try:
        Path(args.json_out).write_text(json.dumps(doc, indent=1) + "\n")
    except OSError as exc:
        raise InputError(f"{args.json_out}: cannot write: {exc.strerror or exc}") from None
    print(f"{len(out)} pattern(s) in {elapsed_ms:.2f} ms -> {args.json_out}")
    return 0


def run_bench(args: argparse.Namespace) -> int:
    if args.frames < 1 or args.samples < 1:
        raise InputError("--frames and --samples must be >= 1")
    from swarmpilot.vision.bench import report

    return 0 if report(args.frames, args.samples) else 1
