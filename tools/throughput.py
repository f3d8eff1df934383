"""Must-show (docs/camera-lidar.md): frames processed per second on one core, as ratios to the sensor rate.

- OpenCV front end (fgnav.vision.frontend.FeatureTracker: KLT + RANSAC + replenishing corners) on a
  640x480 synthetic image sequence (a random texture moving by a few pixels a frame), against 30 Hz;
- visual-inertial smoothing (fgnav run with the camera block) of car-s1 600 s with the synthetic 2 Hz
  camera: camera frames smoothed per second, against 2 Hz.

    taskset -c 0 .venv/bin/python tools/throughput.py
"""
from __future__ import annotations

import os
import tempfile
import time

import cv2
import numpy as np

from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.sim import runner
from fgnav.sim.camera import CameraSim
from fgnav.sim.car_s1 import CarS1
from fgnav.vision.frontend import FeatureTracker


def main():
    print(f"cores: {sorted(os.sched_getaffinity(0))}; load average {os.getloadavg()[0]:.1f}")
    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur((rng.random((1200, 1600)) * 255).astype(np.uint8), (0, 0), 2.5)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX)
    frames = [cv2.warpAffine(base, np.float32([[1, 0, -200 - 3.0 * k], [0, 1, -200 - 1.5 * np.sin(k / 5)]]), (640, 480))
              for k in range(200)]
    tr = FeatureTracker()
    t0 = time.perf_counter()
    for k, img in enumerate(frames):
        tr.process(img, k / 30.0)
    sec = time.perf_counter() - t0
    print(f"front end: {len(frames) / sec:.0f} frames/s of 640x480 with {tr.opt.max_features} features = "
          f"{len(frames) / sec / 30:.1f}x a 30 Hz camera ({tr.stats})")
    with tempfile.TemporaryDirectory() as tmp:
        runner.write(runner.run(CarS1(duration_s=600.0, sensors=(CameraSim(),)), seed=0), tmp)
        rec = read_dataset(tmp)
        opt = RunOptions(progress=False)
        t0 = time.perf_counter()
        sol, summary = run(rec, options=opt)
        sec = time.perf_counter() - t0
        n = len(rec.streams["camera"].frame_times)
        print(f"visual-inertial smoothing: {n} frames in {sec:.1f} s = {n / sec:.0f} frames/s = {n / sec / 2.0:.0f}x the "
              f"2 Hz camera ({summary['factors'].get('camera_tracks')} smart factors; {600.0 / sec:.0f}x real time)")


if __name__ == "__main__":
    main()
