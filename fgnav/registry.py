"""The sensors fgnav knows: one entry per sensor, in the order their blocks are built.

An entry names the sensor (its ``dataset.yaml`` section and ``Recording.streams`` key, ``--without``
name and block name), gives its ``dataset.yaml`` section and the reader of its stream file, says whether
a recording has it, builds its graph block, and says what the Kalman baselines do with it
(:class:`KalmanSupport`: an update class fed the block's ``kalman_view()``, its place among the updates
at a keyframe, and the refusal rule judged from the recording and the options alone; None: the
baselines have no update for it).  A new sensor is its own files (reader, block, model, simulator)
plus one line here (README.md, "Adding a sensor").

Reading a dataset goes through this list (:func:`fgnav.io.dataset.read_dataset`), so it imports only
the readers.  The block and the Kalman update are :class:`Lazy` factories, named by ``"module:Class"``
and imported when a problem is built (:func:`pkgutil.resolve_name`): importing the blocks and the filter's updates brings in
GTSAM and the whole graph, 1.9 s of CPU (user + sys) against 1.4 s for the dataset reader alone
(``python -c "import fgnav.io.dataset, fgnav.graph.problem, fgnav.kalman.ekf"``, three runs each on
the 2-core development machine), which ``fgnav convert`` and ``inspect`` do not need.
``tests/test_structure.py`` counts these names as imports when it looks for import circles.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pkgutil import resolve_name

from .io.baseline import read_baseline
from .io.depth import read_depth
from .io.odometer import read_odometer
from .io.ranges import read_ranges
from .io.wheels import read_wheels
from .lidar.scans import read_scans
from .vision.features import read_features


@dataclass(frozen=True)
class Lazy:
    """A class named ``"module:Class"``, imported when first called: ``Lazy(name)(*args)`` is ``Class(*args)``."""

    name: str

    def __call__(self, *args):
        return resolve_name(self.name)(*args)


def _never(rec, options) -> str | None:
    return None


def _odometer_refusal(rec, options) -> str | None:
    st = rec.streams.get("odometer")
    if st is not None and st.kind == "distance" and options.aiding.odometer.distance_window_m > 0:
        return "odometer distance windows"
    return None


def _range_refusal(rec, options) -> str | None:
    st = rec.streams["ranges"]
    if st.config.measurement != "range":
        return f"{st.config.measurement} ranges"
    if options.ranging.ranges.beacons == "unknown" or any(b.status == "unknown" for b in st.beacons):
        return "beacons of unknown position"
    return None


@dataclass(frozen=True)
class KalmanSupport:
    """What the Kalman baselines do with a sensor.

    Attributes
    ----------
    update : callable or None
        Makes the :class:`fgnav.kalman.aiding.AidingUpdate` from ``(view, problem, layout, calibration,
        gating)`` (a :class:`Lazy` class); None: handled by the filter itself (GNSS, stationary constraints).
    order : int
        Place among the aiding updates applied at a keyframe.
    refuses : callable(rec, options) -> str or None
        Why the filter would refuse the sensor as configured, judged before any block is built.
    """

    update: Callable | None = None
    order: int = 0
    refuses: Callable = _never


@dataclass(frozen=True)
class Sensor:
    """One sensor (see the module documentation).

    Attributes
    ----------
    name : str
        ``dataset.yaml`` section, ``Recording.streams`` key, ``--without`` name, block name.
    present : callable(rec) -> bool
        Whether a recording has the sensor (and the configuration it needs).
    block : callable(rec, options) -> SensorBlock
        Builds its :class:`fgnav.graph.blocks.SensorBlock` (a :class:`Lazy` class).
    section : callable(DatasetConfig) -> section or None, optional
        Its ``dataset.yaml`` section; None: the sensor has no stream file of its own (GNSS is read with
        the IMU, the stationary and non-holonomic constraints have no data).
    reader : callable(path, section) -> (stream, notes), optional
        Validates the section's file (:mod:`fgnav.tables`) into an in-memory stream that knows nothing of
        factors, and warning notes.
    kalman : KalmanSupport or None
    needs_imu : bool
        Left out of a problem without IMU (docs/ranges.md).
    vehicle : bool
        Reads the vehicle calibration (odometer scale factor, mounting angles:
        :class:`fgnav.graph.vehicle.VehicleCalibration`).
    withheld_after : bool
        Can be withheld after a time (``fgnav run --without NAME --after T``; the block drops its data).
    relative_only : bool
        Measures the motion against itself only (camera tracks): a recording without GNSS that has it runs
        with the gauge fixed at the start (:mod:`fgnav.graph.gauge`).  Not the lidar: lidar-inertial
        odometry from the gauge diverged on the synthetic street (160 m in 120 s), so it stays refused.
    noise : callable() -> fgnav.noise.sensors.SensorNoise, optional
        Its groups of factors whose noise factor the noise calibration estimates, where their stated
        sigmas live and how they are scaled (a :class:`Lazy` class of :mod:`fgnav.noise.sensors`;
        docs/integrity.md#noise-calibration); the IMU's are the backbone's, not a sensor's.
    """

    name: str
    present: Callable
    block: Callable
    section: Callable | None = None
    reader: Callable | None = None
    kalman: KalmanSupport | None = None
    needs_imu: bool = False
    vehicle: bool = False
    withheld_after: bool = False
    noise: Callable | None = None
    relative_only: bool = False


SENSORS: tuple[Sensor, ...] = (
    Sensor("gnss", lambda rec: rec.gnss is not None and rec.config.gnss is not None, Lazy("fgnav.graph.gnss_block:GnssBlock"),
           kalman=KalmanSupport(), withheld_after=True, noise=Lazy("fgnav.noise.sensors:GnssNoise")),
    Sensor("zupt", lambda rec: True, Lazy("fgnav.graph.zupt_block:ZuptBlock"), kalman=KalmanSupport(), needs_imu=True),
    Sensor("ranges", lambda rec: "ranges" in rec.streams, Lazy("fgnav.graph.range_block:RangeBlock"),
           lambda cfg: cfg.ranges, read_ranges, KalmanSupport(Lazy("fgnav.kalman.aiding:RangeUpdate"), 4, _range_refusal)),
    Sensor("wheels", lambda rec: "wheels" in rec.streams, Lazy("fgnav.graph.wheel_block:WheelBlock"), lambda cfg: cfg.wheels,
           read_wheels),
    Sensor("depth", lambda rec: "depth" in rec.streams, Lazy("fgnav.graph.depth_block:DepthBlock"), lambda cfg: cfg.depth,
           read_depth, KalmanSupport(Lazy("fgnav.kalman.aiding:DepthUpdate"), 5)),
    Sensor("baseline", lambda rec: rec.config.baseline is not None and "baseline" in rec.streams,
           Lazy("fgnav.graph.baseline_block:BaselineBlock"), lambda cfg: cfg.baseline, read_baseline,
           KalmanSupport(Lazy("fgnav.kalman.aiding:BaselineUpdate"), 3)),
    Sensor("camera", lambda rec: "camera" in rec.streams, Lazy("fgnav.graph.camera_block:CameraBlock"), lambda cfg: cfg.camera,
           read_features, relative_only=True),
    Sensor("lidar", lambda rec: "lidar" in rec.streams, Lazy("fgnav.graph.lidar_block:LidarBlock"), lambda cfg: cfg.lidar,
           read_scans),
    Sensor("odometer", lambda rec: rec.config.odometer is not None and "odometer" in rec.streams,
           Lazy("fgnav.graph.odometer_block:OdometerBlock"), lambda cfg: cfg.odometer, read_odometer,
           KalmanSupport(Lazy("fgnav.kalman.aiding:OdometerSpeedUpdate"), 1, _odometer_refusal),
           vehicle=True, withheld_after=True, noise=Lazy("fgnav.noise.sensors:OdometerNoise")),
    Sensor("nhc", lambda rec: rec.config.odometer is not None, Lazy("fgnav.graph.nhc_block:NhcBlock"),
           kalman=KalmanSupport(Lazy("fgnav.kalman.aiding:NhcUpdate"), 2), vehicle=True, withheld_after=True,
           noise=Lazy("fgnav.noise.sensors:NhcNoise")),
    Sensor("second_imu", lambda rec: "second_imu" in rec.streams, Lazy("fgnav.graph.second_imu_block:SecondImuBlock"),
           needs_imu=True),  # a second IMU on the vehicle, offline only (docs/multi-imu.md)
)

#: sensor name -> entry
BY_NAME = {s.name: s for s in SENSORS}

#: the sensors ``--without NAME --after T`` can withhold after a time
WITHHELD_AFTER = tuple(s.name for s in SENSORS if s.withheld_after)
