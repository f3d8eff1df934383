"""Online mode: the same graph as the offline smoother, built and solved as the data arrive.

    nav = OnlineNavigator(config, frame, run_options, sink=MemorySink(frame))
    nav.push_imu(t_s, gyro_b, accel_b)           # body frame (FLU), SI; one sample or an array of them
    nav.push_gnss(gnss_chunk)                    # a GnssStream of one or more epochs
    nav.push("odometer", odometer_chunk)         # any other stream, in its reader's stream type
    est = nav.keyframe_estimate()                # newest keyframe, with covariance
    now = nav.propagated()                       # IMU-rate state at the newest IMU sample, with covariance
    nav.close()

or, for a recorded dataset, :func:`replay` / :func:`run_online` (``fgnav run DATASET --mode online``).

How it works (details in ``docs/online.md``):

- **Stream buffer.**  Each stream arrives in time order; the streams may be interleaved with a delay of
  up to ``online.max_delay_s``: a keyframe is made only once every aiding stream has delivered beyond
  it, or the IMU is ``max_delay_s`` ahead of it.  A measurement arriving later than that is dropped
  and counted (it can no longer be a keyframe).
- **Start-up.**  The first stretch of data (until the alignment can find a heading) is solved by the
  batch smoother (:func:`fgnav.graph.initial.WindowedInitializer` and batch LM) and loaded into the
  fixed-lag smoother, which marginalises all but the recent states.
- **Keyframes** are placed causally (:class:`fgnav.graph.streaming.CausalKeyframes`); the backbone
  factors (``ImuFactor`` between keyframes, bias process between bias nodes) are built as each
  keyframe arrives with :mod:`fgnav.graph.problem`'s own functions; the sensor blocks are the batch
  blocks run over a short window of the stream (:class:`fgnav.graph.streaming.BlockWindow`).
- **Fixed-lag smoother** (:mod:`fgnav.solvers.fixed_lag`): iSAM2 (QR) with marginalisation of
  keyframes older than ``lag_s`` (kept longer when a block's decisions are delayed, e.g. stop
  detection, and back to each aiding stream's last measurement, up to ``hold_s``, so chained states
  such as a receiver bias link across gaps).
- **Robust weights** are recomputed from post-fit residuals (IRLS over the linearised factors of the
  last ``relinearize_horizon_s``, as the batch outer loop does) when a new factor ends up far from the
  new estimate and every few updates; a factor whose weight or linearisation moved is replaced.
- **Outputs**: the estimate of each keyframe ``lag_s`` after it (``trajectory.csv``: the causal
  solution), right after its own update (``trajectory_filtered.csv``), bias nodes, sensor tables,
  per-update latency.
- **Failures** (an indeterminate system, a marginalisation that cannot be done, an IMU gap, a clock
  jump) are logged with the variable, its time and the aiding streams missing around it; the smoother
  is re-anchored on the last good marginals (or re-started) and the run goes on
  (:mod:`fgnav.online.recovery`).  Any other exception is a bug and propagates.

The package: :mod:`~fgnav.online.navigator` (the loop), :mod:`~fgnav.online.streams` (buffers and
keyframe decisions), :mod:`~fgnav.online.startup`, :mod:`~fgnav.online.state` (one smoother's
bookkeeping), :mod:`~fgnav.online.irls`, :mod:`~fgnav.online.publisher` (outputs),
:mod:`~fgnav.online.anchor` and :mod:`~fgnav.online.recovery` (failures), :mod:`~fgnav.online.tail`
(the IMU-rate state), :mod:`~fgnav.online.replay` (recorded datasets).
"""
from .irls import linearization_moved
from .navigator import OnlineNavigator, check_online_options
from .records import BiasRecord, KeyframeRecord, LatencyHistogram, NavEstimate, OnlineStats, propagated_row
from .replay import replay, run_method, run_online, table_view

__all__ = ["BiasRecord", "KeyframeRecord", "LatencyHistogram", "NavEstimate", "OnlineNavigator", "OnlineStats",
           "check_online_options", "linearization_moved", "propagated_row", "replay", "run_method", "run_online",
           "table_view"]
