"""The sensors fgnav knows: one entry per sensor, in the order their blocks are built.

An entry names the sensor (its ``dataset.yaml`` section and ``Recording.streams`` key, ``--without``
name and block name), says whether a recording has it, builds its graph block, and says what the
Kalman baselines do with it (:class:`KalmanSupport`: an update class fed the block's
``kalman_view()``, its place among the updates at a keyframe, and the refusal rule judged from the
recording and the options alone; None: the baselines have no update for it).  A new sensor is its own
files (reader, block, model, simulator) plus one line here.

The stream readers are keyed by the same name in :data:`fgnav.io.streams.STREAM_READERS`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .graph.baseline_block import BaselineBlock
from .graph.camera_block import CameraBlock
from .graph.depth_block import DepthBlock
from .graph.gnss_block import GnssBlock
from .graph.lidar_block import LidarBlock
from .graph.nhc_block import NhcBlock
from .graph.odometer_block import OdometerBlock
from .graph.range_block import RangeBlock
from .graph.wheel_block import WheelBlock
from .graph.zupt_block import ZuptBlock
from .kalman.aiding import BaselineUpdate, DepthUpdate, NhcUpdate, OdometerSpeedUpdate, RangeUpdate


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
    update : type or None
        An :class:`fgnav.kalman.aiding.AidingUpdate` taking ``(view, problem, layout, calibration,
        gating)``; None: handled by the filter itself (GNSS, stationary constraints).
    order : int
        Place among the aiding updates applied at a keyframe.
    refuses : callable(rec, options) -> str or None
        Why the filter would refuse the sensor as configured, judged before any block is built.
    """

    update: type | None = None
    order: int = 0
    refuses: Callable = _never


@dataclass(frozen=True)
class Sensor:
    """One sensor (see the module documentation)."""

    name: str
    present: Callable
    block: Callable
    kalman: KalmanSupport | None = None


SENSORS: tuple[Sensor, ...] = (
    Sensor("gnss", lambda rec: rec.gnss is not None and rec.config.gnss is not None, GnssBlock, KalmanSupport()),
    Sensor("zupt", lambda rec: True, ZuptBlock, KalmanSupport()),
    Sensor("ranges", lambda rec: "ranges" in rec.streams, RangeBlock, KalmanSupport(RangeUpdate, 4, _range_refusal)),
    Sensor("wheels", lambda rec: "wheels" in rec.streams, WheelBlock),
    Sensor("depth", lambda rec: "depth" in rec.streams, DepthBlock, KalmanSupport(DepthUpdate, 5)),
    Sensor("baseline", lambda rec: rec.config.baseline is not None and "baseline" in rec.streams, BaselineBlock,
           KalmanSupport(BaselineUpdate, 3)),
    Sensor("camera", lambda rec: "camera" in rec.streams, CameraBlock),
    Sensor("lidar", lambda rec: "lidar" in rec.streams, LidarBlock),
    Sensor("odometer", lambda rec: rec.config.odometer is not None and "odometer" in rec.streams, OdometerBlock,
           KalmanSupport(OdometerSpeedUpdate, 1, _odometer_refusal)),
    Sensor("nhc", lambda rec: rec.config.odometer is not None, NhcBlock, KalmanSupport(NhcUpdate, 2)),
)

#: sensor name -> entry
BY_NAME = {s.name: s for s in SENSORS}
