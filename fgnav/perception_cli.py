"""Command-line subcommands of the camera, lidar and target-tracking parts (docs/camera-lidar.md), registered by
:func:`add_parsers` into ``fgnav``'s parser:

- ``fgnav lidar-odometry LOG --out OUT [--relations FILE]``: a CARMEN 2-D laser + odometry log through
  lidar odometry and the planar pose graph; writes ``trajectory2d.csv`` and, with relations, prints the
  benchmark's relative errors (odometry alone vs fgnav);
- ``fgnav track DATASET --out OUT``: S3 target tracking (smoother and EKF) of a dataset with a
  ``target_tracking`` section; writes ``target_tracks.csv`` (smoothed, with covariances) and
  ``target_tracks_ekf.csv``, and prints RMS errors when the dataset has a target truth;
- ``fgnav features IMAGES --out features.csv [--camera camera.yaml]``: the OpenCV front end over a folder
  of images with ``images.csv``.
"""
from __future__ import annotations

from pathlib import Path


def cmd_lidar_odometry(args) -> int:
    import numpy as np
    import pandas as pd

    from .io.atomic import write_csv
    from .lidar.carmen import read_carmen
    from .lidar.odometry import LidarOdometry2D, LidarOdometryOptions, between2
    from .lidar.planar_graph import PlanarPoseGraph
    from .lidar.relations import read_relations, relative_errors

    log = read_carmen(args.log, max_range_m=args.max_range)
    odo = between2(log.odom_xyt[:-1], log.odom_xyt[1:])
    lo = LidarOdometry2D(LidarOdometryOptions(mode=args.mode), log.laser_in_robot_xyt)
    f = lo.run([log.points(k) for k in range(len(log))], odo)
    g = PlanarPoseGraph(log.t_s, odo, lidar=f)
    xyt, P = g.solve(marginals=not args.no_marginals)
    rate = 1.0 / float(np.median(np.diff(log.t_s)))
    print(f"fgnav lidar-odometry: {len(log)} scans ({rate:.2f} Hz), {len(f)} registrations ({args.mode}), "
          f"{sum(x.registration.is_degenerate for x in f)} degenerate; {(len(log) - 1) / lo.seconds:.0f} scans/s "
          f"({(len(log) - 1) / lo.seconds / rate:.0f}x real time); graph {g.stats['seconds']:.1f} s")
    out = Path(args.out)
    data = {"t_s": log.t_s, "x_m": xyt[:, 0], "y_m": xyt[:, 1], "theta_rad": xyt[:, 2]}
    if P is not None:
        data.update(sigma_x_m=np.sqrt(P[:, 0, 0]), sigma_y_m=np.sqrt(P[:, 1, 1]), sigma_theta_rad=np.sqrt(P[:, 2, 2]))
    write_csv(out / "trajectory2d.csv", pd.DataFrame(data))
    if args.relations:
        rel = read_relations(args.relations)
        for label, x in (("wheel odometry", log.odom_xyt), ("fgnav", xyt)):
            e = relative_errors(log.t_s, x, rel)
            print(f"  {label:15s} on {e['n']} relations: translational {e['trans_abs_mean_m']:.4f} +- {e['trans_abs_std_m']:.4f} m, "
                  f"rotational {e['rot_abs_mean_deg']:.3f} +- {e['rot_abs_std_deg']:.3f} deg")
    print(f"  trajectory written to {out / 'trajectory2d.csv'} (body poses in the odometry frame)")
    return 0


def cmd_track(args) -> int:
    import numpy as np
    import pandas as pd

    from .io.atomic import write_csv
    from .tracking.data import Rig
    from .tracking.track import read_tracking, track_errors, track_table, track_target

    rig = Rig.from_trajectory(pd.read_csv(args.rig_trajectory)) if args.rig_trajectory else None
    inp = read_tracking(args.dataset, rig=rig)
    out = Path(args.out)
    tabs, tabs_ekf = [], []
    for tid in inp.target_ids():
        sm, ekf = track_target(inp, tid, args.model)
        tabs.append(track_table(sm, tid))
        tabs_ekf.append(track_table(ekf, tid))
        line = f"target {tid}: {len(sm.t_s)} epochs, {args.model.upper()}, smoother {sm.stats['outer_iterations']} outer passes"
        if inp.truth is not None and np.any(inp.truth.target_id == tid):
            es, _, _ = track_errors(sm, inp.truth.of(tid), inp.rig)
            ee, _, _ = track_errors(ekf, inp.truth.of(tid), inp.rig)
            line += (f"; RMS x/y smoother {1e3 * es['rms_x_m']:.2f}/{1e3 * es['rms_y_m']:.2f} mm, "
                     f"EKF {1e3 * ee['rms_x_m']:.2f}/{1e3 * ee['rms_y_m']:.2f} mm (rig axes); smoother ANEES {es['anees_pos']:.2f}")
        print(line)
    write_csv(out / "target_tracks.csv", pd.concat(tabs, ignore_index=True))
    write_csv(out / "target_tracks_ekf.csv", pd.concat(tabs_ekf, ignore_index=True))
    print(f"tracks written to {out / 'target_tracks.csv'} (smoothed) and {out / 'target_tracks_ekf.csv'} (EKF)")
    return 0


def cmd_features(args) -> int:
    from .io.atomic import write_csv
    from .vision.camera import CameraModel, load_camera_config
    from .vision.frontend import FrontEndOptions, track_image_folder

    cam = CameraModel.from_config(load_camera_config(args.camera)) if args.camera else None
    feats, stats = track_image_folder(args.images, FrontEndOptions(max_features=args.max_features), cam)
    write_csv(args.out, feats)
    print(f"fgnav features: {stats['frames']} frames, {feats['track_id'].nunique()} tracks, "
          f"{stats['rejected_ransac']} matches rejected by RANSAC, {stats['lost_klt']} lost by KLT; written to {args.out}")
    return 0


def add_parsers(sub) -> None:
    """Add the subcommands to ``fgnav``'s subparsers."""
    lo = sub.add_parser("lidar-odometry", help="2-D laser + wheel odometry (CARMEN log): lidar odometry and pose graph")
    lo.add_argument("log", help="CARMEN log (.clf, .clf.gz, .clf.bz2)")
    lo.add_argument("--out", required=True, help="output folder")
    lo.add_argument("--relations", help="benchmark relations (t1 t2 x y z roll pitch yaw) to evaluate against")
    lo.add_argument("--mode", choices=["map", "scan"], default="map", help="scan-to-local-map (default) or scan-to-scan")
    lo.add_argument("--max-range", type=float, default=50.0, metavar="M", help="readings at or beyond this are no return")
    lo.add_argument("--no-marginals", action="store_true", help="skip the pose covariances")
    lo.set_defaults(func=cmd_lidar_odometry)

    tr = sub.add_parser("track", help="S3 target tracking: factor-graph smoother and EKF of camera + 2-D lidar detections")
    tr.add_argument("dataset", help="dataset folder with a target_tracking section")
    tr.add_argument("--out", required=True, help="output folder")
    tr.add_argument("--model", choices=["cv", "ctrv"], default="ctrv", help="target motion model (default ctrv)")
    tr.add_argument("--rig-trajectory", metavar="CSV", help="moving rig: fgnav's trajectory.csv of the rig")
    tr.set_defaults(func=cmd_track)

    fe = sub.add_parser("features", help="OpenCV front end: track corners through a folder of images")
    fe.add_argument("images", help="folder with images.csv (t_s, file)")
    fe.add_argument("--out", required=True, help="features.csv to write")
    fe.add_argument("--camera", help="camera.yaml (undistorts before RANSAC)")
    fe.add_argument("--max-features", type=int, default=200)
    fe.set_defaults(func=cmd_features)
