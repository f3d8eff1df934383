"""Run options: how fgnav builds and solves the graph (distinct from what the dataset *is*).

Defaults are what a post-processing user wants without thinking; every option can be set from the
command line or from a YAML file given with ``fgnav run --options FILE``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import ConfigError


class _Strict(BaseModel):
    # validate_assignment: a value set by a command-line flag is checked like one from an options file
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class KeyframeOptions(_Strict):
    """Where the graph has states."""

    #: keyframes at every GNSS epoch, plus regular ones so no interval exceeds this [s]
    max_interval_s: float = Field(default=1.0, gt=0)
    #: a regular keyframe closer than this to a GNSS epoch is dropped [s]
    min_interval_s: float = Field(default=0.05, gt=0)
    #: spacing of IMU bias nodes (bias piecewise constant between them) [s]
    bias_interval_s: float = Field(default=10.0, gt=0)


class GnssOptions(_Strict):
    """How GNSS enters the graph."""

    #: use the receiver's velocity columns when the file has them
    use_velocity: bool = True
    #: robust kernel on the GNSS position residual (norm of the whitened 3-vector)
    robust: Literal["none", "huber", "cauchy", "tukey", "gm"] = "huber"
    #: kernel threshold in sigmas
    robust_threshold: float = Field(default=5.0, gt=0)
    #: graduated non-convexity of a redescending kernel over the outer loop (see fgnav.graph.robust)
    gnc: bool = False
    #: simulated outages: (start_s, duration_s) pairs on the dataset time base; epochs inside are withheld
    outages: list[tuple[float, float]] = Field(default_factory=list)


class ZuptOptions(_Strict):
    """Zero-velocity and heading-hold constraints while stationary (see :mod:`fgnav.graph.zupt_block`)."""

    #: detect stops from GNSS and odometer speed and constrain velocity, attitude and position there
    enabled: bool = True
    #: velocity while standing [m/s] (suspension sway)
    sigma_velocity_mps: float = Field(default=0.02, gt=0)
    #: attitude change while standing, per sqrt(second) [deg]: between keyframes dt apart
    #: ``sigma * sqrt(dt / 1 s)`` (a random walk: the same hold at any keyframe rate; per pair with 1 s keyframes)
    sigma_rotation_deg: float = Field(default=0.02, gt=0)
    #: displacement while standing, per sqrt(second) [m] (as the attitude)
    sigma_translation_m: float = Field(default=0.02, gt=0)
    #: detector: window length [s], speed above which a window moves [m/s], shortest stop [s]
    window_s: float = Field(default=0.5, gt=0)
    #: a window whose speed exceeds this moves [m/s]
    max_speed_mps: float = Field(default=0.2, gt=0)
    #: shortest stop that gets constraints [s]
    min_duration_s: float = Field(default=2.0, gt=0)
    #: keyframes closer than this to the start or end of a stop get no constraint [s]
    edge_margin_s: float = Field(default=0.5, ge=0)


class SolverOptions(_Strict):
    """Batch solver settings."""

    #: Levenberg-Marquardt iterations per outer pass, at most
    max_iterations: int = Field(default=100, ge=1)
    #: LM stops when the relative decrease of the error is below this
    relative_error_tol: float = Field(default=1e-6, gt=0)
    #: outer relinearisation of the linearised factors (lever arms, robust weights, gravity)
    max_outer_iterations: int = Field(default=6, ge=1)
    #: stop the outer loop when relinearising moves no GNSS prediction by more than this many sigmas
    outer_tol_sigma: float = Field(default=0.01, gt=0)
    #: compute the marginal covariances (the sigmas of every output); off saves time
    marginals: bool = True


class InitOptions(_Strict):
    """Initialisation (alignment) settings."""

    #: GNSS horizontal speed above which the course gives the heading [m/s]
    min_course_speed_mps: float = Field(default=3.0, gt=0)
    #: prior sigmas on the first state (loose: they only regularise)
    prior_attitude_deg: float = Field(default=10.0, gt=0)
    #: prior sigma of the first position [m]
    prior_position_m: float = Field(default=100.0, gt=0)
    #: prior sigma of the first velocity [m/s]
    prior_velocity_mps: float = Field(default=10.0, gt=0)


# --- dual-antenna baseline and automatic alignment (docs/baseline-and-alignment.md) ----------------------------------------

class BaselineOptions(_Strict):
    """How the dual-antenna baseline enters the graph (see :mod:`fgnav.graph.baseline_block`)."""

    #: "angles": the receiver's baseline direction; "phases": its single-difference carrier phases
    #: instead (fractional part only; needs ``baseline.phase`` in dataset.yaml)
    use: Literal["angles", "phases"] = "angles"
    #: robust kernel on each epoch's whitened residual (2-D norm; per satellite for phases)
    robust: Literal["none", "huber", "cauchy"] = "huber"
    #: threshold of that kernel [sigmas]
    robust_threshold: float = Field(default=4.0, gt=0)
    #: heading jumps: a centred window of this length [s] whose weighted mean azimuth residual is more
    #: than jump_threshold_sigma of its own sigma (and at least jump_min_deg) away from zero is a jump
    jump_window_s: float = Field(default=4.0, gt=0)
    #: jump test threshold (see jump_window_s) [sigmas]
    jump_threshold_sigma: float = Field(default=5.0, gt=0)
    #: smallest azimuth offset that counts as a jump [deg]
    jump_min_deg: float = Field(default=0.3, ge=0)


class AlignmentOptions(_Strict):
    """Automatic initial alignment (see :mod:`fgnav.alignment`)."""

    #: heading source: "auto" picks the best available (baseline, gyrocompassing, GNSS course)
    heading: Literal["auto", "baseline", "gyrocompass", "course"] = "auto"
    #: gyrocompassing is used only when its predicted heading sigma is below this [deg]
    max_gyrocompass_sigma_deg: float = Field(default=1.0, gt=0)
    #: static test of the start on a disturbed base: window of the means [s]
    static_window_s: float = Field(default=5.0, gt=0)


class AttitudeOptions(_Strict):
    """Attitude aiding and alignment: dual-antenna baseline and initial alignment."""

    baseline: BaselineOptions = Field(default_factory=BaselineOptions)
    alignment: AlignmentOptions = Field(default_factory=AlignmentOptions)


# --- range beacons, robust estimation, vehicles without IMU, wheel odometry (docs/ranges.md) --------------

class RangeOptions(_Strict):
    """How ranges to beacons enter the graph (see :mod:`fgnav.graph.range_block`)."""

    #: robust kernel on each whitened range residual: none, huber, cauchy, tukey, gm (Geman-McClure)
    robust: Literal["none", "huber", "cauchy", "tukey", "gm"] = "huber"
    #: kernel threshold in sigmas
    robust_threshold: float = Field(default=3.0, gt=0)
    #: graduated non-convexity of a redescending kernel over the outer loop (see fgnav.graph.robust)
    gnc: bool = False
    #: "as_given": beacons as beacons.yaml says; "unknown": estimate every beacon (range-only SLAM)
    beacons: Literal["as_given", "unknown"] = "as_given"
    #: an unknown beacon is initialised (from the trajectory estimated so far, see beacon_init) once the
    #: predicted 1-sigma of its position is below this many range sigmas and the geometry has no mirror ambiguity
    init_max_sigma: float = Field(default=5.0, gt=0)
    #: 3-D snapshot fixes from near-coplanar beacons have a mirror solution about their mean height:
    #: "any" takes the better fit, "above"/"below" the side the vehicle is on (aircraft over ground stations)
    fix_side: Literal["any", "above", "below"] = "any"
    #: unknown beacons: "search" (every minimum of the robust range cost over the range circles, the best
    #: taken once no other fits within init_ambiguity_chi2 of it, then GNC) or "closed_form" (closed-form
    #: multilateration refined by Huber IRLS, which takes whichever mirror image is nearer)
    beacon_init: Literal["search", "closed_form"] = "search"
    #: "search": the second minimum must fit this much worse (chi-square; 2 ln 1000) before the best is taken
    init_ambiguity_chi2: float = Field(default=13.8, gt=0)
    #: "search": the track a beacon is seen from must bend by this much (RMS distance from its principal
    #: axis over its extent) before the side of the track the beacon is on counts as known
    init_min_bend: float = Field(default=0.02, ge=0)
    #: "interpolate": ranges at their own time stamps tied to the two neighbouring keyframes by the motion
    #: model, keyframes every keyframe_interval_s; "keyframe": a keyframe at every range epoch; "auto":
    #: interpolate when the range epochs come more often than keyframe_interval_s (docs/ranges.md)
    timing: Literal["auto", "interpolate", "keyframe"] = "auto"
    #: keyframe grid when the ranges are interpolated [s]
    keyframe_interval_s: float = Field(default=0.1, gt=0)


class KinematicOptions(_Strict):
    """Backbone of a vehicle without IMU (see :mod:`fgnav.graph.kinematic`).

    White-noise acceleration (constant velocity) between keyframes, per axis of the working frame, and
    a random walk of the attitude when no sensor measures rotation.
    """

    #: white-noise acceleration density, horizontal and vertical [m/s^2/sqrt(Hz)]
    accel_h_mps2_per_sqrt_hz: float = Field(default=0.5, gt=0)
    #: white-noise acceleration density, vertical [m/s^2/sqrt(Hz)]
    accel_v_mps2_per_sqrt_hz: float = Field(default=0.1, gt=0)
    #: attitude random walk when nothing measures rotation [deg/sqrt(s)]
    attitude_rw_deg_per_sqrt_s: float = Field(default=5.0, gt=0)
    #: planar vehicle (height, roll and pitch held at the first state's): "auto" when the ranges are 2-D
    planar: Literal["auto", "yes", "no"] = "auto"
    #: sigmas of the planar constraint on height [m] and on roll and pitch [deg] at each keyframe
    planar_sigma_m: float = Field(default=0.01, gt=0)
    #: sigma of the planar constraint on roll and pitch at each keyframe [deg]
    planar_sigma_deg: float = Field(default=0.1, gt=0)
    #: keyframes at every range / odometry epoch plus fill so that no interval exceeds this [s]
    max_interval_s: float = Field(default=1.0, gt=0)
    #: initialisation windows grow to this length [s]
    init_window_s: float = Field(default=30.0, gt=0)


class WheelOptions(_Strict):
    """Differential-drive wheel odometry (see :mod:`fgnav.graph.wheel_block`)."""

    #: motion the wheels do not measure, per metre travelled: sideways slip [m/m], height [m/m], roll and
    #: pitch [deg/m] (a planar vehicle; large values free them)
    sigma_lateral_m_per_m: float = Field(default=0.01, gt=0)
    #: height change the wheels do not measure, per metre travelled [m/m]
    sigma_vertical_m_per_m: float = Field(default=0.01, gt=0)
    #: roll and pitch change the wheels do not measure, per metre travelled [deg/m]
    sigma_tilt_deg_per_m: float = Field(default=0.5, gt=0)
    #: floor of those sigmas for an interval without motion
    sigma_floor_m: float = Field(default=1e-4, gt=0)


class RangingOptions(_Strict):
    """Range beacons, the IMU-less kinematic backbone and wheel odometry (docs/ranges.md)."""

    ranges: RangeOptions = Field(default_factory=RangeOptions)
    kinematic: KinematicOptions = Field(default_factory=KinematicOptions)
    wheels: WheelOptions = Field(default_factory=WheelOptions)


# --- odometer, non-holonomic constraint, calibration states, GNSS quality control (docs/odometer.md) --------

class OdometerOptions(_Strict):
    """How the odometer enters the graph (see :mod:`fgnav.graph.odometer_block`)."""

    #: odometer samples -> speed at each keyframe: "window" (least-squares polynomial over the samples
    #: nearest the keyframe, evaluated at its time; when keyframes come more often than every
    #: ``min_samples`` samples -- 10 Hz keyframes, 10 Hz odometer -- over groups of ``min_samples``
    #: samples on a fixed time grid, at the keyframe nearest each group's middle) or "interpolate"
    #: (the two samples around it)
    keyframe_speed: Literal["window", "interpolate"] = "window"
    #: fewest samples in a keyframe's window (or sample group) for a speed measurement there
    min_samples: int = Field(default=3, ge=2)
    #: robust kernel on the whitened speed residual (wheel slip, skids) and its threshold in sigmas
    robust: Literal["none", "huber", "cauchy"] = "huber"
    #: threshold of that kernel [sigmas]
    robust_threshold: float = Field(default=5.0, gt=0)
    #: spacing of the calibration nodes (scale factor and mounting angles) [s]
    calibration_interval_s: float = Field(default=60.0, gt=0)
    #: random walk of the mounting angles [deg/sqrt(h)]; 0 holds them constant
    mounting_rw_deg_per_sqrt_h: float = Field(default=0.0, ge=0)
    #: distance-travelled factor over windows of this length [m] (S2: 1000; distance and pulse odometers).
    #: Off by default: with the speed factors it adds little and costs much (docs/odometer.md)
    distance_window_m: float = Field(default=0.0, ge=0)
    #: the odometer's distance error per window beyond its scale factor, relative (tyre slip, road)
    distance_sigma_rel: float = Field(default=2e-4, ge=0)


class NhcOptions(_Strict):
    """Non-holonomic constraint: no lateral or vertical velocity of the vehicle (:mod:`fgnav.graph.nhc_block`)."""

    #: sigma of the lateral velocity of the non-slipping point [m/s]
    sigma_lateral_mps: float = Field(default=0.1, gt=0)
    #: sigma of its vertical velocity [m/s]
    sigma_vertical_mps: float = Field(default=0.1, gt=0)
    #: the point that does not slip, body frame [m]; default: odometer.nhc_point_b_m, else the odometer's
    #: measurement point, else the body origin
    point_b_m: tuple[float, float, float] | None = None
    #: prior sigma of the mounting angles when there is no odometer section [deg]
    mounting_sigma_deg: float = Field(default=2.0, gt=0)
    #: robust kernel on the whitened NHC residual
    robust: Literal["none", "huber", "cauchy"] = "huber"
    #: threshold of that kernel [sigmas]
    robust_threshold: float = Field(default=5.0, gt=0)


class GnssQcOptions(_Strict):
    """GNSS quality control beyond the robust kernel: S1's two-pass screening (:mod:`fgnav.graph.gnss_qc`)."""

    #: after the first pass, reject every window whose normalised GNSS-minus-solution scatter is too large
    two_pass: bool = False
    #: length of the screening windows [s]
    window_s: float = Field(default=5.0, gt=0)
    #: threshold on the standard deviation of the normalised position residuals in a window [sigmas]
    threshold_sigma: float = Field(default=3.0, gt=0)


class LeverArmOptions(_Strict):
    """GNSS antenna lever arm as a state (off by default)."""

    #: estimate the antenna lever arm as a state (also: fgnav run --estimate-lever-arm)
    estimate: bool = False
    #: prior sigma per axis around dataset.yaml's gnss.lever_arm_b_m [m]
    sigma_m: float = Field(default=0.3, gt=0)


class TimeOffsetOptions(_Strict):
    """GNSS time offset as a state: receiver stamp minus the true time of the fix (off by default; docs/calibration.md)."""

    #: estimate a constant GNSS time offset (in an options file: aiding: {gnss_time_offset: {estimate: true}})
    estimate: bool = False
    #: prior sigma around zero [s]; the model is second order in the offset, valid for |offset| < 0.5 s
    sigma_s: float = Field(default=0.5, gt=0)


class ImuScaleOptions(_Strict):
    """IMU scale-factor errors as states, accelerometer and gyro per axis (off by default; docs/calibration.md)."""

    #: estimate the six scale-factor errors (in an options file: aiding: {imu_scale: {estimate: true}})
    estimate: bool = False
    #: prior sigma of an accelerometer scale-factor error [ppm]
    accel_sigma_ppm: float = Field(default=10000.0, gt=0)
    #: prior sigma of a gyro scale-factor error [ppm]
    gyro_sigma_ppm: float = Field(default=10000.0, gt=0)
    #: the axes estimated (a car determines accel_x, accel_y, gyro_z well; the others weakly: docs/calibration.md)
    axes: list[Literal["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]] = Field(
        default_factory=lambda: ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"], min_length=1)


class AidingOptions(_Strict):
    """Odometer, non-holonomic constraint, GNSS lever arm and quality control, data withholding (docs/odometer.md)."""

    odometer: OdometerOptions = Field(default_factory=OdometerOptions)
    nhc: NhcOptions = Field(default_factory=NhcOptions)
    gnss_qc: GnssQcOptions = Field(default_factory=GnssQcOptions)
    gnss_lever_arm: LeverArmOptions = Field(default_factory=LeverArmOptions)
    gnss_time_offset: TimeOffsetOptions = Field(default_factory=TimeOffsetOptions)  # docs/calibration.md
    imu_scale: ImuScaleOptions = Field(default_factory=ImuScaleOptions)  # docs/calibration.md
    #: sensor name -> time [s] after which its data are withheld (``fgnav run --without gnss --after T``;
    #: the sensors that can be are the registry's ``withheld_after`` ones, checked when the blocks are built)
    withhold_after_s: dict[str, float] = Field(default_factory=dict)


# --- camera (docs/camera-lidar.md) -------------------------------------------------------------------------------

class CameraOptions(_Strict):
    """How tracked features enter the graph (see :mod:`fgnav.graph.camera_block`)."""

    #: use frames at least this far apart (a keyframe selection) [s]; 0 uses every frame.  0.2 s: a 20 Hz
    #: camera's every fourth frame, real time on one core with 150 tracks at the same accuracy as every
    #: second frame (mav-indoor: docs/camera-lidar.md#visual-inertial-odometry-without-gnss)
    frame_interval_s: float = Field(default=0.2, ge=0)
    #: a track needs this many inlier views
    min_views: int = Field(default=3, ge=2)
    #: no triangulation below this angle between the rays of a track [deg]
    min_parallax_deg: float = Field(default=1.0, ge=0)
    #: observations with a reprojection error above this many pixel sigmas are wrong matches
    outlier_sigma: float = Field(default=5.0, gt=0)
    #: Huber kernel on a track's RMS reprojection error [sigmas]
    robust: Literal["none", "huber", "cauchy"] = "huber"
    #: threshold of that kernel [sigmas]
    robust_threshold: float = Field(default=2.0, gt=0)
    #: landmarks farther than this from a camera are not used [m]
    max_range_m: float = Field(default=150.0, gt=0)
    #: the image stands still when the median track displacement over zupt.window_s is below this
    #: many pixel sigmas (the camera's half of the standstill detector, fgnav.graph.camera_block)
    standstill_flow_sigma: float = Field(default=4.0, gt=0)


class LidarOptions(_Strict):
    """How lidar scans enter the graph (see :mod:`fgnav.graph.lidar_block`)."""

    #: register the scans nearest to multiples of this interval (they become keyframes) [s]; 0: every scan
    scan_interval_s: float = Field(default=0.5, ge=0)
    #: "map": against the last map_scans scans; "scan": against the previous scan
    mode: Literal["map", "scan"] = "map"
    #: number of previous scans in the local map (mode map)
    map_scans: int = Field(default=4, ge=1)
    #: registration: open3d point-to-plane ICP or generalised ICP
    method: Literal["point_to_plane", "gicp"] = "point_to_plane"
    #: voxel size of the down-sampling before registration [m]; 0: none
    voxel_m: float = Field(default=0.3, ge=0)
    #: largest point-to-point distance of an ICP correspondence [m]
    max_correspondence_m: float = Field(default=1.0, gt=0)
    #: Huber loss width inside ICP [m]
    huber_m: float = Field(default=0.1, gt=0)
    #: ICP iterations, at most
    max_iterations: int = Field(default=30, ge=1)
    #: Huber kernel of the relative-pose factors [sigmas]
    robust_threshold: float = Field(default=3.0, gt=0)
    #: multiplies the registration's information matrix (1: as computed)
    information_scale: float = Field(default=1.0, gt=0)
    #: correct the motion distortion of sweeps with per-point times (gyro + estimated velocity)
    deskew: bool = True


# --- online mode: fixed-lag smoother over a stream (docs/online.md) ------------------------------------------

class OnlineOptions(_Strict):
    """The online mode (``fgnav run --mode online``; :mod:`fgnav.online`, ``docs/online.md``)."""

    #: states older than this are marginalised, and the written estimate of a keyframe is the one
    #: available this long after it (the causal solution) [s]
    lag_s: float = Field(default=10.0, ge=0)
    #: how much later than the IMU an aiding measurement may arrive and still be used [s]; keyframes
    #: wait at most this long for the aiding streams
    max_delay_s: float = Field(default=0.5, ge=0)
    #: the smoother reaches back to each aiding stream's last measurement for at most this long, so
    #: that chained states (a receiver bias) link across gaps [s]
    hold_s: float = Field(default=120.0, ge=0)
    #: robust weights and linearisation points of the linearised factors newer than this are re-checked [s]
    relinearize_horizon_s: float = Field(default=5.0, ge=0)
    #: re-weighting passes per update that adds aiding factors (post-fit IRLS)
    irls_iterations: int = Field(default=2, ge=0)
    #: ... when a new factor is further than this from the new estimate [sigma], and every this many updates
    irls_trigger_sigma: float = Field(default=3.0, gt=0)
    #: ... and every this many updates
    irls_every: int = Field(default=10, ge=1)
    #: keyframes are marginalised this many at a time (the cost of one marginalisation hardly depends on it)
    marginalize_every: int = Field(default=10, ge=1)
    #: the blocks are looked at when an aiding epoch arrives and at least this often otherwise [s]
    #: (0: at every keyframe)
    window_every_s: float = Field(default=0.5, ge=0)
    #: older keyframes are written in batches this long (lag L to L + this) [s]
    output_batch_s: float = Field(default=1.0, ge=0)
    #: a linearised factor is replaced when its whitened residual moved by more than this [sigma], or a whitened
    #: Jacobian row by more than this relative to the row's own norm (fgnav.online.linearization_moved)
    relinearize_tol_sigma: float = Field(default=0.01, gt=0)
    #: data before the oldest decision the blocks' windows see (stop detection) [s]
    context_s: float = Field(default=5.0, ge=0)
    #: "gtsam-ifls": GTSAM's IncrementalFixedLagSmoother; "isam2": fgnav's own marginalisation on iSAM2
    engine: Literal["gtsam-ifls", "isam2"] = "gtsam-ifls"
    #: linear solver of the online smoother
    factorization: Literal["QR", "CHOLESKY"] = "QR"
    #: iSAM2 relinearises a variable whose update exceeds these: attitude [rad], position [m],
    #: velocity [m/s], IMU biases (SI), the blocks' variables (SI).  The IMU factor is linear in
    #: position, velocity and (to first order) bias up to the attitude, so attitude is what matters;
    #: the linearised sensor factors are relinearised by the online mode itself.
    relinearize_rotation_rad: float = Field(default=5e-3, gt=0)
    #: iSAM2 relinearisation threshold of position [m]
    relinearize_position_m: float = Field(default=1.0, gt=0)
    #: iSAM2 relinearisation threshold of velocity [m/s]
    relinearize_velocity_mps: float = Field(default=0.2, gt=0)
    #: iSAM2 relinearisation threshold of the IMU biases (SI units)
    relinearize_other: float = Field(default=0.1, gt=0)
    #: iSAM2 relinearisation threshold of the blocks' variables (SI units)
    relinearize_block: float = Field(default=1.0, gt=0)
    #: start-up: at least this much data [s]; at most this much buffered while waiting for motion [s];
    #: start this long after the GNSS speed first exceeds init.min_course_speed_mps [s]; retry every [s]
    init_min_s: float = Field(default=10.0, gt=0)
    #: start-up: most data buffered while waiting for motion [s]
    init_max_s: float = Field(default=900.0, gt=0)
    #: start-up: start this long after the GNSS speed first exceeds init.min_course_speed_mps [s]
    init_after_motion_s: float = Field(default=10.0, ge=0)
    #: start-up: retry every [s]
    init_retry_s: float = Field(default=60.0, gt=0)
    #: keyframe spacing of the start-up batch (the stretch before the vehicle first moves can be long) [s]
    startup_keyframe_interval_s: float = Field(default=1.0, gt=0)
    #: marginal covariances of the written estimates
    covariances: bool = True
    #: write the IMU-rate propagated state every this many IMU samples (propagated.csv; 0: never)
    propagated_every: int = Field(default=0, ge=0)
    #: record the resident memory every this many updates
    memory_every: int = Field(default=50, ge=1)
    #: an IMU time stamp this far behind the previous one is a clock reset: start again [s]
    clock_reset_s: float = Field(default=1.0, gt=0)
    #: an IMU gap up to this long is bridged (state carried at constant velocity, uncertainty grown);
    #: a longer one starts the navigation again after it [s]
    max_bridge_s: float = Field(default=5.0, ge=0)
    #: a block whose factors make an update fail is left out this long (for good the second time) [s]
    quarantine_s: float = Field(default=60.0, ge=0)
    #: growth of the attitude [rad/s] and velocity [m/s^2] uncertainty across a bridged IMU gap
    gap_rate_radps: float = Field(default=0.05, gt=0)
    #: growth of the velocity uncertainty across a bridged IMU gap [m/s^2]
    gap_accel_mps2: float = Field(default=2.0, gt=0)
    #: replay at the recording's pace instead of as fast as possible
    realtime: bool = False
    #: replay: aiding measurements reach the navigator this long after their time stamp [s]
    replay_latency_s: float = Field(default=0.0, ge=0)


class IntegrityOptions(_Strict):
    """Integrity of the solution: screening before the solve, checks after it (docs/integrity.md)."""

    #: screen GNSS for slips (sign flips, swapped axes) and gross errors before the solve
    screen_gnss: bool = True
    #: speed bound of the GNSS screening when the file has no velocities [m/s]
    max_speed_mps: float = Field(default=100.0, gt=0)
    #: fixes further than this from the origin declared in dataset.yaml stop the run [m]
    max_origin_distance_m: float = Field(default=1.0e6, gt=0)
    #: noise scale (residual scatter over stated sigma) above which the status is degraded
    noise_scale_degraded: float = Field(default=2.0, gt=1)
    #: noise scale (residual scatter over stated sigma) above which the status is failed
    noise_scale_failed: float = Field(default=10.0, gt=1)
    #: noise scale below which the stated noise is reported as pessimistic (no change of status)
    noise_scale_low: float = Field(default=0.3, gt=0, lt=1)
    #: share of a sensor's measurements down-weighted (robust weight < 0.5) above which the status is degraded
    downweighted_degraded: float = Field(default=0.05, gt=0, le=1)
    #: share of a sensor's measurements down-weighted (robust weight < 0.5) above which the status is failed
    downweighted_failed: float = Field(default=0.3, gt=0, le=1)
    #: share of GNSS epochs rejected before the solve above which the status is degraded
    rejected_degraded: float = Field(default=0.1, gt=0, le=1)
    #: share of GNSS epochs rejected before the solve above which the status is failed
    rejected_failed: float = Field(default=0.5, gt=0, le=1)
    #: distance of a calibration state from zero, in prior sigmas above which the status is degraded
    calibration_prior_degraded: float = Field(default=10.0, gt=0)
    #: distance of a calibration state from zero, in prior sigmas above which the status is failed
    calibration_prior_failed: float = Field(default=30.0, gt=0)
    #: longest stretch at the start in which the vehicle moves before the first GNSS fix (inertial navigation
    #: alone, backwards from that fix) above which the status is failed [s]
    max_unaided_start_s: float = Field(default=60.0, gt=0)
    #: odometry without GNSS (the gauge at the start): a keyframe with fewer camera tracks in its factors
    #: is poorly tracked (docs/camera-lidar.md#can-a-vio-result-be-trusted)
    min_camera_tracks: int = Field(default=20, ge=1)
    #: longest poorly tracked stretch above which the status is degraded (the IMU bridges it alone) [s]
    camera_gap_degraded_s: float = Field(default=1.0, gt=0)
    #: longest poorly tracked stretch above which the status is failed [s]
    camera_gap_failed_s: float = Field(default=5.0, gt=0)
    #: fewest measurements of a sensor for its noise scale to be judged
    min_measurements: int = Field(default=20, ge=1)
    #: re-solve once with a sensor's sigmas scaled by its measured noise scale when it is above
    #: ``noise_scale_degraded`` (GNSS, whose sigmas come with the data); only with ``noise_calibration`` off
    rescale_noise: bool = True
    #: multiply the reported sigmas by the a-posteriori noise factor when it is above 1
    inflate_sigmas: bool = True
    #: estimate every sensor group's noise factor from the residuals (variance components) and solve with it:
    #: ``auto`` solves once with the stated noise and calibrates only when the residuals reject it; ``true``
    #: always calibrates (from the Allan start); ``false``: the stated noise and the one-shot GNSS rescale
    #: (docs/integrity.md#noise-calibration)
    noise_calibration: Literal["auto"] | bool = "auto"
    #: bounds of a noise factor (calibrated sigma over stated sigma)
    noise_factor_min: float = Field(default=0.05, gt=0, lt=1)
    #: upper bound of a noise factor (calibrated sigma over stated sigma)
    noise_factor_max: float = Field(default=50.0, gt=1)
    #: stop the calibration when no factor changes by more than this fraction between solves
    noise_calibration_tol: float = Field(default=0.05, gt=0)
    #: most solves of the noise calibration
    noise_calibration_max_solves: int = Field(default=8, ge=2)
    #: a group's factor is estimated only when its effective redundancy (residual degrees of freedom, fewer when
    #: its residuals are correlated in time) is at least this
    noise_min_redundancy: float = Field(default=10.0, gt=0)
    #: a noise factor outside [1/x, x] makes the status degraded (the stated noise was that far off)
    noise_factor_degraded: float = Field(default=3.0, gt=1)
    #: IMU white-noise starting values from Allan deviations of the stationary stretches, when any are this long [s]
    allan_min_duration_s: float = Field(default=20.0, gt=0)
    #: the exit status of ``fgnav run``: non-zero when the status is at least this bad ("never": always 0)
    fail_on: Literal["failed", "degraded", "never"] = "failed"


class RunOptions(_Strict):
    """All options of ``fgnav run``."""

    #: offline: smooth the whole recording at once; online: replay it through the fixed-lag smoother (docs/online.md)
    mode: Literal["offline", "online"] = "offline"
    #: aiding sensors to leave out (ablations), e.g. ["odometer"]
    without: list[str] = Field(default_factory=list)
    keyframes: KeyframeOptions = Field(default_factory=KeyframeOptions)
    gnss: GnssOptions = Field(default_factory=GnssOptions)
    zupt: ZuptOptions = Field(default_factory=ZuptOptions)
    solver: SolverOptions = Field(default_factory=SolverOptions)
    init: InitOptions = Field(default_factory=InitOptions)
    camera: CameraOptions = Field(default_factory=CameraOptions)  # docs/camera-lidar.md
    lidar: LidarOptions = Field(default_factory=LidarOptions)  # docs/camera-lidar.md
    attitude: AttitudeOptions = Field(default_factory=AttitudeOptions)  # baseline, alignment (docs/baseline-and-alignment.md)
    ranging: RangingOptions = Field(default_factory=RangingOptions)  # ranges, no-IMU backbone, wheels (docs/ranges.md)
    aiding: AidingOptions = Field(default_factory=AidingOptions)  # odometer, NHC, calibration, GNSS QC (docs/odometer.md)
    online: OnlineOptions = Field(default_factory=OnlineOptions)  # fixed-lag smoother over a stream (docs/online.md)
    integrity: IntegrityOptions = Field(default_factory=IntegrityOptions)  # docs/integrity.md
    #: progress bars on stderr (drawn only when stderr is a terminal)
    progress: bool = True


def load_options(path: str | Path) -> RunOptions:
    """Read run options from a YAML file (unknown keys are errors)."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read options: {exc}") from None
    try:
        return RunOptions.model_validate(raw)
    except ValidationError as err:
        msgs = [f"{path}: field '{'.'.join(map(str, e['loc']))}': {e['msg']}" for e in err.errors()]
        raise ConfigError("\n".join(msgs)) from None
