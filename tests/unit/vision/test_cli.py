"""`swarmpilot vision detect IMAGE --camera CAM.yaml --json OUT` (DESIGN 10)."""

import json
from pathlib import Path

import cv2
import numpy as np

from swarmpilot.gcs.cli import main

FRONT = Path(__file__).resolve().parents[3] / "config" / "cameras" / "front.yaml"


def test_detect_writes_the_documented_json(scene, tmp_path):
    pl = scene.pattern_at_cam([0.4, -0.2, 2.0], 20)
    img = tmp_path / "frame.png"
    cv2.imwrite(str(img), scene.render([pl]))
    out = tmp_path / "out.json"
    assert main(["vision", "detect", str(img), "--camera", str(FRONT), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc) == {"detections", "time_ms"}
    (d,) = doc["detections"]
    assert set(d) == {"u_px", "v_px", "position_m", "id"} and d["id"] is None
    truth = scene.truth_cam(pl)
    assert np.linalg.norm(np.array(d["position_m"]) - truth) / np.linalg.norm(truth) < 0.02
    uv = scene.cam.project(truth)
    assert abs(d["u_px"] - uv[0]) < 1.0 and abs(d["v_px"] - uv[1]) < 1.0


def test_detect_rejects_bad_inputs_with_one_line_errors(tmp_path, capsys):
    out = tmp_path / "out.json"
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.full((100, 100), 128, np.uint8))
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    for args in (["vision", "detect", str(tmp_path / "none.png"), "--camera", str(FRONT), "--json", str(out)],
                 ["vision", "detect", str(small), "--camera", str(FRONT), "--json", str(out)],
                 ["vision", "detect", str(junk), "--camera", str(FRONT), "--json", str(out)],
                 ["vision", "detect", str(small), "--camera", str(FRONT), "--json", str(out),
                  "--pattern-diameter-m", "-1"]):
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("swarmpilot vision:") and "\n" not in err
    assert not out.exists()
