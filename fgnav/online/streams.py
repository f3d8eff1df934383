"""The online mode's input side: the stream buffers, the recordings cut out of them, and which new
aiding epochs must become keyframes.

:class:`Streams` owns the IMU buffer and one :class:`~fgnav.graph.streaming.AidingBuffer` per aiding
stream and cuts :class:`~fgnav.recording.Recording` windows out of them (for the start-up, the blocks'
windows and the classification).  :class:`EpochClassifier` asks the blocks, built over the new epochs,
which of them tie to one exact state (:meth:`SensorBlock.required_epochs
<fgnav.graph.blocks.SensorBlock.required_epochs>`): those become keyframes.
"""
from __future__ import annotations

import logging

import numpy as np

from ..errors import FgnavError
from ..graph.problem import MAX_IMU_GAP_S, build_blocks
from ..graph.streaming import AidingBuffer, ImuBuffer, select_epochs
from ..recording import Recording

log = logging.getLogger("fgnav")

#: how far back the blocks that classify new aiding epochs may look for a stream's previous epoch [s]
_CLASSIFY_CONTEXT_S = 2.0


class Streams:
    """The buffered input: IMU samples and aiding epochs, in time order.

    Parameters
    ----------
    config, frame
        The dataset's configuration and working frame (for the recordings cut out of the buffers).
    names : iterable of str
        Aiding streams (``"gnss"`` first when the configuration has GNSS).
    """

    def __init__(self, config, frame, names):
        self.cfg = config
        self.frame = frame
        self._names = list(names)
        #: aiding stream -> [epochs classified, of them keyframes, of them no other stream's epoch]
        self.counts: dict[str, list] = {}
        self.reset()

    def reset(self) -> None:
        """Empty buffers (a clock reset: what came before belongs to another time base)."""
        self.imu = ImuBuffer()
        self.aiding: dict[str, AidingBuffer] = {name: AidingBuffer(name) for name in self._names}

    # ---------------------------------------------------------------- input checks
    @staticmethod
    def finite_imu(t_s, gyro_radps, accel_mps2, dt_s, reject):
        """The samples as arrays, those with a non-finite value (or a non-positive ``dt_s``) removed and
        counted with ``reject(stream, n, why)``."""
        t = np.atleast_1d(np.asarray(t_s, float))
        w = np.asarray(gyro_radps, float).reshape(len(t), 3)
        f = np.asarray(accel_mps2, float).reshape(len(t), 3)
        dt = None if dt_s is None else np.broadcast_to(np.asarray(dt_s, float), t.shape).copy()
        ok = np.isfinite(t) & np.isfinite(w).all(axis=1) & np.isfinite(f).all(axis=1)
        if dt is not None:
            ok &= np.isfinite(dt) & (dt > 0)
        if not ok.all():
            reject("imu", int((~ok).sum()), "non-finite values")
            t, w, f = t[ok], w[ok], f[ok]
            dt = None if dt is None else dt[ok]
        return t, w, f, dt

    def append_imu(self, t, w, f, dt, reject, dt0_s: float):
        """Append the samples in time order (others removed and counted); ``dt`` None: the time since
        the previous sample (``dt0_s`` for the very first).  Returns ``(t, dt, w, f)`` appended, or None."""
        t_prev = self.imu.t_last
        running = np.maximum.accumulate(np.concatenate([[t_prev], t]))[:-1]
        order = t > running
        if not order.all():
            reject("imu", int((~order).sum()), "time not increasing")
            t, w, f = t[order], w[order], f[order]
            dt = None if dt is None else dt[order]
            if len(t) == 0:
                return None
        if dt is None:
            dt = np.diff(np.concatenate([[t_prev], t]))
            if not np.isfinite(t_prev):
                dt[0] = dt0_s
        self.imu.append(t, dt, w, f)
        return t, dt, w, f

    def accept(self, name: str, chunk, released: float, stats, max_delay_s: float) -> bool:
        """Buffer epochs of aiding stream ``name``: those with a non-finite value, a non-positive sigma or
        a time not increasing are rejected, those at or before ``released`` (the stream was released
        beyond them: keyframes and keyframe decisions were made) dropped as late; counted in ``stats``.
        Returns whether anything was left to look at."""
        buf = self.aiding.get(name)
        if buf is None:
            raise FgnavError(f"stream {name!r} was not declared: known streams are {sorted(self.aiding)}")
        t = np.asarray(chunk.t_s, float)
        good = np.isfinite(t)
        if name == "gnss":
            good &= np.isfinite(chunk.lat_deg) & np.isfinite(chunk.lon_deg) & np.isfinite(chunk.h_m)
            good &= np.isfinite(chunk.sigma_enu_m).all(axis=1) & (chunk.sigma_enu_m > 0).all(axis=1)
        running = np.maximum.accumulate(np.concatenate([[buf.t_last], np.where(np.isfinite(t), t, -np.inf)]))[:-1]
        good &= t > running
        if not good.all():
            stats.reject(name, int((~good).sum()), "non-finite value, non-positive sigma or time not increasing")
            chunk, t = select_epochs(chunk, good), t[good]
        if len(t) == 0:
            return False
        late = t <= released
        if late.any():
            n = int(late.sum())
            stats.late_dropped[name] = stats.late_dropped.get(name, 0) + n
            if stats.late_dropped[name] <= 5:
                log.warning("%s epoch at t = %.3f s arrived after the stream was released to %.3f s "
                            "(more than online.max_delay_s = %g s late): not used", name, t[late][0],
                            released, max_delay_s)
            buf.t_last = max(buf.t_last, float(t[-1]))
            chunk = select_epochs(chunk, ~late)
        if len(chunk.t_s):
            buf.append(chunk)
        return True

    def imu_gap_after(self, t_last: float, T: float, span_s: float):
        """``(t_last, t_after)`` when the next keyframe interval (at most ``span_s`` long) would cross an
        IMU gap longer than :data:`fgnav.graph.problem.MAX_IMU_GAP_S` (``t_after``: end of the first
        sample after it), else None."""
        imu = self.imu
        seg = imu.samples_between(t_last, min(T, imu.t_last))
        if len(seg) == 0:
            return None
        big = np.flatnonzero(seg.dt_s > MAX_IMU_GAP_S)
        if not len(big):
            return None
        k = int(big[0])
        if seg.t_s[k] - seg.dt_s[k] > t_last + span_s:
            return None  # keyframes still fit before the gap
        return t_last, float(seg.t_s[k])

    # ---------------------------------------------------------------- reading
    def release_time(self, max_delay_s: float) -> float:
        """Stream time up to which every stream is complete (or waited for long enough)."""
        t_imu = self.imu.t_last
        if not self.aiding:
            return t_imu
        seen = min(b.t_last for b in self.aiding.values())
        return float(min(t_imu, max(seen, t_imu - max_delay_s)))

    def epochs_in(self, t0: float, t1: float) -> np.ndarray:
        """Every aiding epoch in ``(t0, t1]`` (unsorted, one stream after another)."""
        return np.concatenate([b.times_in(t0, t1) for b in self.aiding.values()] + [np.empty(0)])

    def any_epoch_in(self, t0: float, t1: float) -> bool:
        return any(len(b.times_in(t0, t1)) for b in self.aiding.values())

    def last_epochs_before(self, t: float) -> list[float]:
        """Each stream's latest epoch before ``t`` (streams without one left out)."""
        out = [b.last_before(t) for b in self.aiding.values()]
        return [x for x in out if x is not None]

    def missing_around(self, t: float, half_width_s: float) -> list[str]:
        """Aiding streams without an epoch within ``half_width_s`` of ``t``."""
        return [n for n, b in self.aiding.items() if not len(b.times_in(t - half_width_s, t + half_width_s))]

    def trim_before(self, t_s: float, slack_s: float = 0.0) -> None:
        self.imu.trim_before(t_s)
        for b in self.aiding.values():
            b.trim_before(t_s, slack_s=slack_s)

    def drop_until(self, t_s: float) -> None:
        """Forget every IMU sample ending before ``t_s`` and every aiding epoch before it (a restart)."""
        self.imu.drop_until(t_s)
        for b in self.aiding.values():
            b.trim_before(t_s)

    def recording(self, t0: float, t1: float, imu=None, lead: bool = False) -> Recording:
        """A Recording of the buffered data: IMU covering ``[t0, t1]``, aiding epochs inside it.

        ``lead``: a stream none of whose epochs is a keyframe (an odometer: its samples are fitted
        around keyframes) also brings its last epoch before ``t0``, so that a window of a single short
        keyframe interval (10 Hz keyframes just after a re-anchor) still holds two of its samples.
        Without it the block cannot be built there, and a block that shares its variables (the
        non-holonomic constraint, on the vehicle calibration's nodes) falls back to a variable of its
        own that the rest of the stream does not have.
        """
        imu = imu if imu is not None else self.imu.covering(t0, t1)
        gnss = self.aiding["gnss"].window(t0, t1) if "gnss" in self.aiding else None
        streams = {}
        for name, buf in self.aiding.items():
            if name != "gnss":
                prev = buf.last_before(t0) if lead and self.leads(name) else None
                s = buf.window(t0 if prev is None else prev, t1)
                if s is not None:
                    streams[name] = s
        return Recording(self.cfg, self.frame, imu, gnss, None, streams=streams, source="online")

    def leads(self, name: str) -> bool:
        """Whether no epoch of stream ``name`` is a keyframe of its own (an odometer: its epochs that
        are keyframes are another stream's epochs too, and most are not keyframes)."""
        c = self.counts.get(name)
        return c is not None and c[2] == 0 and c[1] < c[0]

    def count_required(self, a: float, t1: float, required: list) -> None:
        """Per stream, how many of its epochs in ``(a, t1]`` the blocks want as keyframes, and how many of
        those are no other stream's epoch (what the blocks say, not the fallback)."""
        times = {name: buf.times_in(a, t1) for name, buf in self.aiding.items()}
        for name, t in times.items():
            if not len(t):
                continue
            req = np.isin(t, required)
            others = np.concatenate([u for n, u in times.items() if n != name] + [np.empty(0)])
            c = self.counts.setdefault(name, [0, 0, 0])
            c[0] += len(t)
            c[1] += int(req.sum())
            c[2] += int((req & ~np.isin(t, others)).sum())


class EpochClassifier:
    """Which aiding epochs must be keyframes, decided once per epoch as the stream is released.

    Parameters
    ----------
    streams : Streams
    view_options : RunOptions
        The options the blocks are built with online.
    imu_dt_s : float
        Nominal IMU sample interval [s].
    """

    def __init__(self, streams: Streams, view_options, imu_dt_s: float):
        self.streams = streams
        self.opt = view_options
        self.imu_dt_s = imu_dt_s
        self.reset(-np.inf)

    def reset(self, classified_to: float) -> None:
        self.required: set = set()
        self.classified_to = classified_to

    def required_between(self, t0: float, t1: float) -> np.ndarray:
        """Aiding epochs in ``(t0, t1]`` that the blocks want as keyframes."""
        if t1 > self.classified_to:
            a = self.classified_to
            new_times = self.streams.epochs_in(a, t1)
            if len(new_times):
                self.required.update(self._classify(a, t1, new_times))
            self.classified_to = t1
        return np.array(sorted(t for t in self.required if t0 < t <= t1))

    def forget_before(self, t: float) -> None:
        if self.required:
            self.required = {x for x in self.required if x > t - 1e-9}

    def _classify(self, a: float, t1: float, new_times: np.ndarray) -> list:
        """Which new aiding epochs must be keyframes: the blocks built over just those epochs say."""
        lo = float(new_times.min())
        # the blocks are built from each stream's previous epoch on (and a few IMU samples before):
        # over the new epochs alone a block may refuse the data (an odometer needs two samples, a
        # single new epoch covers one IMU sample), and every epoch of a stream that no block ties to
        # a state would then become a keyframe (10 Hz keyframes from a 10 Hz odometer).  Only the
        # new epochs' answers are used.
        t0 = lo - 2.0 * self.imu_dt_s
        for prev in self.streams.last_epochs_before(lo):
            if prev >= lo - _CLASSIFY_CONTEXT_S:
                t0 = min(t0, prev)
        rec = self.streams.recording(t0, t1)
        out = [float(t) for t in new_times]
        if len(rec.imu) >= 2:
            try:
                blocks = build_blocks(rec, self.opt)
                req = np.concatenate([np.asarray(b.required_epochs(), float) for b in blocks] + [np.empty(0)])
                out = [float(t) for t in req if a < t <= t1]
            except FgnavError as exc:
                log.debug("classifying aiding epochs in (%.3f, %.3f] s failed (%s): all become keyframes", a, t1, exc)
                return out
            self.streams.count_required(a, t1, out)
        return out
