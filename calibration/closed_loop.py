"""Closed-loop tracking: pace a rig run by where a camera sees the sheet (beyond the paper).

The paper pulls its strings open loop. Here a camera watches the sheet while the rig runs:
:class:`CameraWatch` grabs frames on its own thread and tracks each against the plan
(:class:`calibration.sheet_tracking.SheetTracker`: the fold progress ``t_est`` the sheet is
at, and whether its shape deviates); :class:`TrackingPace` is the ``pace`` of
:meth:`rig.fold_runner.FoldRunner.run` and slows the schedule's clock when the sheet lags
the schedule:

    lag = t_plan(image time) - t_est,   rate = clip(1 - (lag - tol) / tol, 0, 1),

so the schedule runs at its planned speed while the sheet is within ``tol`` of fold
progress behind, and holds the winches where they are once it is ``2 tol`` behind (a snag,
a sheet stiffer than modelled), resuming as the sheet catches up. A rate below
``min_rate`` is a hold (0): with a camera that sees the sheet at once, the schedule would
otherwise creep towards ``2 tol`` ever more slowly and never be held, so a sheet that
never follows would never end the run. The rate is never above
1: the run is never faster than the plan, so the safety envelope holds. The pace stops the
run (:class:`rig.errors.RunStopped`, then the rig's safe stop) when the sheet deviates from
every pose of the plan in ``deviation_frames`` consecutive frames, when it has held the
winches for ``max_hold_s``, or when the camera gave no usable frame for ``stale_s``.

Time: the watch and the pace read one :class:`rig.time_source.TimeSource`, which must be
the one the run's :class:`~rig.fold_runner.FoldRunner` (and its bus) runs on. On the wall
clock the watch grabs on a thread of its own; on a virtual clock (the lockstep emulated
bus) it grabs inline, when the pace asks for the latest frame and a period has gone by on
that clock, so a closed-loop run there is the same however busy the machine is.
"""
from __future__ import annotations

import bisect
import logging
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from stringfold.rig import WALL_CLOCK, RunStopped, TimeSource

from .errors import CalibrationError

log = logging.getLogger(__name__)

__all__ = ["Frame", "CameraWatch", "TrackingPace"]


@dataclass(frozen=True)
class Frame:
    """One tracked camera frame: when it was grabbed (s, on the watch's time source) and
    its result (:class:`~calibration.sheet_tracking.TrackResult`, or None with the
    reason)."""

    wall_s: float
    result: object | None
    error: str | None = None


class CameraWatch:
    """Grab and track frames, on a thread of its own or inline (see the module docstring).

    Parameters
    ----------
    grab : callable
        ``grab() -> image`` (h, w) or (h, w, 3) uint8: the camera (or, in a dry run, a
        rendering of the simulated sheet).
    tracker : SheetTracker
    period_s : float
        Least time between grabs (s, on the time source).
    time_source : TimeSource
        The clock shared with the pace and the run (default the wall clock).
    in_thread : bool, optional
        Grab on a thread of its own (the default on the wall clock) or inline in
        :meth:`latest` when a period has gone by (the default on any other time source).
    """

    def __init__(self, grab: Callable[[], np.ndarray], tracker, period_s: float = 0.1, *,
                 time_source: TimeSource = WALL_CLOCK, in_thread: bool | None = None):
        self.grab, self.tracker, self.period_s = grab, tracker, float(period_s)
        self.time_source = time_source
        self.in_thread = time_source is WALL_CLOCK if in_thread is None else bool(in_thread)
        self._latest: Frame | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._running = False
        self._next_s: float | None = None
        self.frames = 0

    def clock(self) -> float:
        """The time source's time (s)."""
        return self.time_source.now()

    def latest(self) -> Frame | None:
        """The last frame tracked (inline: after grabbing one if a period has gone by)."""
        if self._running and not self.in_thread:
            now = self.clock()
            if self._next_s is None or now >= self._next_s - 1e-9:  # (rounding of sums)
                self._next_s = now + self.period_s
                self._grab_one()
        with self._lock:
            return self._latest

    def _grab_one(self) -> float:
        """Grab and track one frame, keep it as the latest; when it was grabbed (s)."""
        start = self.clock()
        try:
            image = self.grab()
            frame = Frame(start, self.tracker.track(image))
        except CalibrationError as exc:  # too few markers seen, ...
            frame = Frame(start, None, str(exc))
        except Exception as exc:  # a camera that fails must not take the run down
            log.exception("camera frame failed")
            frame = Frame(start, None, f"camera: {exc}")
        with self._lock:
            self._latest = frame
            self.frames += 1
        return start

    def _run(self) -> None:
        while not self._stop.is_set():
            start = self._grab_one()
            self._stop.wait(max(0.0, self.period_s - (self.clock() - start)))

    def start(self) -> "CameraWatch":
        self._stop.clear()
        self._running = True
        self._next_s = None
        if self.in_thread:
            self._thread = threading.Thread(target=self._run, name="camera-watch", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None

    def __enter__(self) -> "CameraWatch":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class TrackingPace:
    """The ``pace`` of a rig run from a :class:`CameraWatch` (see the module docstring).

    Parameters
    ----------
    watch : CameraWatch
    schedule : stringfold.planner.Schedule
        The schedule the rig runs (its ``t`` and ``time_s`` map schedule time to fold
        progress; a run's speed scale is read off the duration it passes).
    lag_tolerance : float
        ``tol``, in fold progress (0..1).
    deviation_frames, max_hold_s, stale_s : int, float, float
        When to give up (see the module docstring).
    min_rate : float
        A rate below this (0..1) holds the winches (0).

    Attributes
    ----------
    history : list of tuple
        Per call ``(time_s, schedule_s, rate, t_est or None, lag or None)`` (s on the
        watch's time source, s of the schedule, 0..1, fold progress, fold progress).
    """

    def __init__(self, watch: CameraWatch, schedule, *, lag_tolerance: float = 0.1,
                 deviation_frames: int = 3, max_hold_s: float = 15.0, stale_s: float = 3.0,
                 min_rate: float = 0.05):
        if not 0 < lag_tolerance < 1:
            raise CalibrationError("lag_tolerance must be in (0, 1)")
        if not 0 <= min_rate < 1:
            raise CalibrationError("min_rate must be in [0, 1)")
        self.min_rate = float(min_rate)
        self.watch = watch
        self.times = np.asarray(schedule.time_s, dtype=float) - schedule.time_s[0]
        self.progress = np.asarray(schedule.t, dtype=float)
        self.tol, self.deviation_frames = lag_tolerance, deviation_frames
        self.max_hold_s, self.stale_s = max_hold_s, stale_s
        self.history: list[tuple] = []
        self._walls: list[float] = []
        self._scheds: list[float] = []
        self._used: float | None = None
        self._deviating = 0
        self._rate = 1.0
        self._held_since: float | None = None
        self._start = watch.clock()
        self._seen_s = self._start  # the last frame that showed the sheet (or the start)

    def _schedule_at(self, wall: float) -> float:
        """Where the schedule's clock was at a past wall time."""
        i = bisect.bisect_right(self._walls, wall)
        if i == 0:
            return 0.0
        return self._scheds[i - 1]

    def __call__(self, schedule_s: float, duration_s: float) -> float:
        now = self.watch.clock()
        self._walls.append(now)
        self._scheds.append(schedule_s)
        frame = self.watch.latest()
        t_est = lag = None
        if frame is None or frame.wall_s < self._start:
            if now - self._start > self.stale_s:
                raise RunStopped(f"the camera gave no frame in {self.stale_s:g} s", [])
        elif frame.wall_s != self._used:
            self._used = frame.wall_s
            if frame.result is None:
                log.warning("camera: %s", frame.error)
            else:
                r = frame.result
                self._seen_s = frame.wall_s
                self._deviating = self._deviating + 1 if r.deviation else 0
                if self._deviating >= self.deviation_frames:
                    raise RunStopped(
                        f"the camera sees the sheet off the plan in {self._deviating} frames in a "
                        f"row (at t = {r.t_est:.2f}, {r.reasons()})", [])
                scale = self.times[-1] / duration_s if duration_s > 0 else 1.0
                t_plan = float(np.interp(self._schedule_at(frame.wall_s) * scale, self.times,
                                         self.progress))
                t_est = float(r.t_est)
                lag = t_plan - t_est
                rate = float(np.clip(1.0 - (lag - self.tol) / self.tol, 0.0, 1.0))
                self._rate = 0.0 if rate < self.min_rate else rate
        if frame is not None and now - frame.wall_s > self.stale_s + self.watch.period_s:
            raise RunStopped(f"the camera's last frame is {now - frame.wall_s:.1f} s old", [])
        # timed from the last frame that showed the sheet: a camera failing on every frame
        # keeps its latest frame new, and the run must not go on blind at the last rate
        if frame is not None and frame.result is None and now - self._seen_s > self.stale_s:
            raise RunStopped(f"the camera has not seen the sheet for {self.stale_s:g} s "
                             f"({frame.error})", [])
        if self._rate == 0.0:
            self._held_since = now if self._held_since is None else self._held_since
            if now - self._held_since > self.max_hold_s:
                raise RunStopped(f"the sheet has not followed the schedule for "
                                 f"{self.max_hold_s:g} s (winches held): a snag?", [])
        else:
            self._held_since = None
        self.history.append((now, schedule_s, self._rate, t_est, lag))
        return self._rate
