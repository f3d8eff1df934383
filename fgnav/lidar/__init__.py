"""Lidar: scan readers (``scans.csv`` index with ``.npy``/``.ply``/``.pcd`` files, CARMEN 2-D laser logs),
registration (open3d ICP / generalised ICP in 3-D, point-to-line ICP in 2-D) with information matrices
from the registration cost, degeneracy detection, motion-distortion correction, lidar odometry, and a
planar pose graph for 2-D laser + wheel odometry robots.  See ``docs/camera-lidar.md``.
"""
