"""``ShoeOptions.trim_s``: every stance shortened at both ends, the recording's first and last samples kept
(docs/pedestrian.md, stance detection)."""
from __future__ import annotations

import numpy as np

from fgnav.masks import true_runs
from fgnav.pedestrian.stance import ShoeOptions, detect_stance

RATE_HZ = 200.0
G = 9.80665


def _steps():
    """Still 2 s, then four steps of a 0.4 s swing (the foot turning at 300 deg/s) and a 0.6 s stance, still
    to the end: stances [0, 2.0), [2.4, 3.0), ..., the last running to the end."""
    t = np.arange(0, 6.8, 1 / RATE_HZ)
    swing = np.zeros(len(t), bool)
    for k in range(4):
        a = 2.0 + k * 1.0
        swing |= (t >= a) & (t < a + 0.4)
    gyro = np.zeros((len(t), 3))
    gyro[swing, 1] = np.radians(300.0)
    accel = np.tile([0.0, 0.0, G], (len(t), 1))
    return t, gyro, accel


def test_trim_shortens_each_inner_stance_end_and_keeps_the_recording_ends():
    t, gyro, accel = _steps()
    plain = detect_stance(t, gyro, accel, ShoeOptions())
    trimmed = detect_stance(t, gyro, accel, ShoeOptions(trim_s=0.05))
    n = int(round(0.05 * RATE_HZ))
    runs_p, runs_t = true_runs(plain), true_runs(trimmed)
    assert len(runs_p) == len(runs_t) == 5
    assert runs_t[0] == (0, runs_p[0][1] - n)  # the starting standstill keeps its first sample
    assert runs_t[-1] == (runs_p[-1][0] + n, len(t))  # the last keeps the recording's end
    for (a, b), (c, d) in zip(runs_p[1:-1], runs_t[1:-1], strict=True):
        assert (c, d) == (a + n, b - n)


def test_a_stance_shorter_than_the_trim_keeps_its_middle_sample():
    t, gyro, accel = _steps()
    plain = true_runs(detect_stance(t, gyro, accel, ShoeOptions()))
    a, b = plain[1]
    trimmed = true_runs(detect_stance(t, gyro, accel, ShoeOptions(trim_s=0.5)))  # longer than half a stance
    assert trimmed[1] == ((a + b) // 2, (a + b) // 2 + 1)
