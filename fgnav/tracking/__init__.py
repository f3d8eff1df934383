"""Target tracking (S3): a rig with a camera and a 2-D lidar observes a moving target on the ground.

:mod:`~fgnav.tracking.models` (motion and measurement models, numpy, shared by smoother and filter),
:mod:`~fgnav.tracking.ground` (pixel -> ground plane), :mod:`~fgnav.tracking.data` (detections and
the rig), :mod:`~fgnav.tracking.smoother` (the factor-graph smoother), :mod:`~fgnav.tracking.ekf`
(S3's EKF with asynchronous updates).  See ``docs/camera-lidar.md``.
"""
