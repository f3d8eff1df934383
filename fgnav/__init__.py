"""fgnav: factor-graph smoothing for integrated navigation (IMU, GNSS, ...) on GTSAM.

The Python API mirrors the command line::

    import fgnav
    rec = fgnav.read_dataset("data/car-s1-demo")
    sol = fgnav.smooth(rec)                 # offline, full-trajectory batch smoother
    fgnav.write_solution(sol, "out/")
"""
__version__ = "0.1.0"
