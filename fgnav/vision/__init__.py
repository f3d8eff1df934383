"""Cameras: the camera model of ``camera.yaml`` (intrinsics, distortion, body-to-camera extrinsics, time
offset), the ``features.csv`` reader, an OpenCV front end for image sequences (corners, KLT tracking,
RANSAC outlier rejection, track management).  The factors are in :mod:`fgnav.graph.camera_block`.
"""
