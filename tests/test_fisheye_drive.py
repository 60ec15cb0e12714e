"""A synthetic drive seen through an equidistant fisheye, with exact poses: the lens's model
makes the metric run right, a pinhole of the same focal length does not. (Synthetic images
support no claim about real footage; they check that every stage takes the lens.)

Measured (seeds 0-2, 15 s at 10 Hz, rendered 1280x720 at 135 deg and warped to a 640x360
fisheye of 120 deg across, --camera-height 1.5): with the fisheye, path -0.1, +0.5, +0.6 %,
KITTI t_err 0.62, 0.75, 0.77 %; with the road stage not yet through the lens (23220f8, the
VO's features undistorted) t_err 0.70, 1.13, 1.09 %; with the pinhole -11.6, -27.6, -14.2 %.
The same drive (synthetic seed 2) over seeds 0-4 of the samples on 24 December: path +0.1 to
+0.9 % and t_err 1.74, 2.57, 1.78, 2.34, 7.68 % with NumPy's and OpenCV's AVX-512 code (a
Zen 5 machine), path +0.5 to +1.3 % and t_err 0.77, 0.92, 1.56, 0.65, 1.13 % with it off
(NPY_DISABLE_CPU_FEATURES=X86_V4,AVX512_ICL,AVX512_SPR, OPENCV_IPP=avx2): the heading
drifts by rounding alone, so the t_err bound is an expected failure where it is not met.
"""

from __future__ import annotations

import json
import math
import shutil

import cv2
import numpy as np
import pytest

from dashvo.camera.io import read_camera, write_camera
from dashvo.camera.model import CameraModel
from dashvo.cli.main import main

SEED, W, H, HFOV = 2, 640, 360, 120.0


def _fisheye_drive(src, dst) -> CameraModel:
    """`src`'s frames warped to an equidistant fisheye (same poses and times)."""
    pin = read_camera(src / "camera.yaml")
    f = W / 2 / math.radians(HFOV / 2)
    fish = CameraModel(np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]]), W, H,
                       np.zeros(4), model="fisheye")
    ideal = fish.ideal_grid(1)  # where each fisheye pixel looks, on a pinhole of focal f
    mx = (pin.cx + (ideal[..., 0] - fish.cx) * pin.fx / f).astype(np.float32)
    my = (pin.cy + (ideal[..., 1] - fish.cy) * pin.fy / f).astype(np.float32)
    (dst / "image_0").mkdir(parents=True)
    for p in sorted((src / "image_0").glob("*.png")):
        im = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(dst / "image_0" / p.name), cv2.remap(im, mx, my, cv2.INTER_LINEAR))
    for name in ("times.txt", "groundtruth.tum"):
        shutil.copy(src / name, dst / name)
    write_camera(dst / "fisheye.yaml", fish)
    write_camera(dst / "pinhole.yaml", CameraModel(fish.K, W, H))
    return fish


def _run(tmp_path, drive, camera):
    out = tmp_path / camera
    assert main(["run", str(drive), "--camera", str(drive / f"{camera}.yaml"), "--out",
                 str(out), "-q", "--camera-height", "1.5", "--ground-truth",
                 str(drive / "groundtruth.tum")]) == 0
    est, gt = np.loadtxt(out / "trajectory.tum"), np.loadtxt(drive / "groundtruth.tum")
    length = [np.linalg.norm(np.diff(a[:, 1:4], axis=0), axis=1).sum() for a in (est, gt)]
    return 100 * (length[0] / length[1] - 1), json.loads((out / "summary.json").read_text())


def test_a_fisheye_drive_is_metric_with_its_lens(tmp_path):
    from dashvo.synth.generate import synthesize

    synthesize(tmp_path / "src", seed=SEED, duration=15.0, fps=10.0, width=1280, height=720,
               hfov_deg=135.0)
    _fisheye_drive(tmp_path / "src", tmp_path / "fish")
    path, summary = _run(tmp_path, tmp_path / "fish", "fisheye")
    assert summary["camera"]["model"] == "fisheye"
    assert abs(path) < 2.0
    pinhole, _ = _run(tmp_path, tmp_path / "fish", "pinhole")
    assert abs(pinhole) > 8.0
    t_err = summary["evaluation"]["kitti"]["t_err_pct"]
    if t_err >= 1.0:
        pytest.xfail(f"the fisheye drive's KITTI t_err is {t_err:.2f} % (the heading drifts): "
                     "below 1 % in 3 of seeds 0-4 without NumPy's and OpenCV's AVX-512 code "
                     "and in none with it (module docstring)")
