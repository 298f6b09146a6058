"""A rig run paced by a camera, journaled: the parts of ``stringfold track run``.

:mod:`calibration.closed_loop` has the watch and the pace; this module puts them on a
journaled rig run (:func:`stringfold.rig.run_session.fold_journaled`, as ``rig run``):

- :class:`VideoSource`: the camera, ``--camera INDEX|VIDEO_FILE`` through OpenCV's
  ``VideoCapture``; its frames must have the size ``camera.json`` was calibrated at. A
  video file gives its frames one per grab, in order (one per period of the watch: on a
  virtual clock, one per period of virtual time), and at its end no more frames (the pace
  stops the run when the camera has not seen the sheet for its ``stale_s``);
- :func:`tracker_from_dir`: the :class:`~calibration.sheet_tracking.SheetTracker` of a
  calibration folder (``camera.json``, ``markers.json``);
- :func:`has_winch_fits`: whether that folder also holds spool or tension fits (then the
  rig reads them, as ``rig run --calibration``);
- :class:`JournaledPace`: the ``pace`` of the run, a
  :class:`~calibration.closed_loop.TrackingPace` that also journals every frame it uses
  (event ``frame``, its JSON detail: ``frame``, ``time_s``, ``t_plan``, ``t_est``, ``lag``,
  ``rate``, ``deviation``, ``max_rel``, ``rms_rel``, ``normal_deg_max``, ``markers``,
  ``error``) and turns a stop for a deviating sheet into :class:`SheetDeviates` (exit
  code 3, the verdict), the other stops (a sheet that has not followed, a camera that lost
  it) staying the rig's :class:`~stringfold.rig.RunStopped` (exit code 4). It also stops
  the run when no frame has shown the sheet for the pace's ``stale_s`` (the pace itself
  counts from the last frame, which a camera that fails every frame keeps new).
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np

from stringfold.planner import EXIT_VERDICT
from stringfold.rig import RunStopped

from .closed_loop import CameraWatch, Frame, TrackingPace
from .errors import CalibrationError, TrackingError

log = logging.getLogger(__name__)

__all__ = ["JournaledPace", "SheetDeviates", "VideoSource", "has_winch_fits",
           "tracker_from_dir"]


class SheetDeviates(RunStopped):
    """The camera saw the sheet off the plan in too many frames in a row: the run was
    stopped safely, and the verdict is "no" (exit code 3)."""

    exit_code = EXIT_VERDICT


class VideoSource:
    """A camera (device index) or a video file, read with OpenCV.

    Parameters
    ----------
    spec : str
        ``"0"``, ``"1"`` ...: a camera device; anything else: a video file.
    image_size : (int, int), optional
        ``(width, height)`` the frames must have (``camera.json``'s); a camera is asked for
        it.

    Attributes
    ----------
    is_file : bool
    fps : float
        The file's (or the camera's) frame rate, 0 when unknown.
    frames : int
        Frames read so far.

    Raises
    ------
    CalibrationError
        A camera or file that does not open or gives no frame, or frames of another size
        than ``image_size`` (exit code 2, before anything moves).
    """

    def __init__(self, spec: str, image_size: tuple[int, int] | None = None) -> None:
        self.spec = str(spec)
        self.is_file = not self.spec.isdigit()
        if self.is_file and not Path(self.spec).is_file():
            raise CalibrationError("no such video file (give a camera's index, e.g. 0, or a "
                                   "video file)", self.spec)
        self.cap = cv2.VideoCapture(self.spec if self.is_file else int(self.spec))
        if not self.cap.isOpened():
            raise CalibrationError("OpenCV cannot open this " +
                                   ("video file" if self.is_file else "camera"), self.spec)
        if not self.is_file:
            self.cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a queue of old
            if image_size is not None:
                self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, image_size[0])
                self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, image_size[1])
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.frames = 0
        ok, first = self.cap.read()
        if not ok or first is None:
            self.close()
            raise CalibrationError("gives no frame", self.spec)
        # a file's first frame is its first; a camera's would be stale by the run's start
        self._first: np.ndarray | None = first if self.is_file else None
        size = (first.shape[1], first.shape[0])
        if image_size is not None and tuple(image_size) != size:
            self.close()
            raise CalibrationError(f"frames are {size[0]} x {size[1]} px, camera.json was "
                                   f"calibrated at {image_size[0]} x {image_size[1]} px", self.spec)
        self.size = size

    def grab(self) -> np.ndarray:
        """The next frame (BGR or gray uint8).

        Raises
        ------
        TrackingError
            The end of the video file, or a camera that gave no frame (the watch keeps it
            as a frame without a result: the pace stops the run once that lasts).
        """
        if self._first is not None:
            image, self._first = self._first, None
        else:
            ok, image = self.cap.read()
            if not ok or image is None:
                raise TrackingError(f"the end of the video after {self.frames} frames"
                                    if self.is_file else "the camera gave no frame", self.spec)
        self.frames += 1
        return image

    def close(self) -> None:
        self.cap.release()

    def __enter__(self) -> VideoSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def tracker_from_dir(calibration_dir, record, *, markers=None, threshold_rel: float = 0.03,
                     angle_threshold_deg: float = 10.0):
    """The sheet tracker of a calibration folder.

    Parameters
    ----------
    calibration_dir : path
        Holds ``camera.json`` (``stringfold calibrate camera``) and, unless ``markers`` is
        given, ``markers.json`` (``stringfold calibrate markers``).
    record : PlanRecord
        The plan.
    markers : path, optional
        Another ``markers.json``.

    Returns
    -------
    SheetTracker

    Raises
    ------
    CalibrationError
        A missing or bad file, or markers made for another plan (exit code 2).
    """
    from .sheet_tracking import SheetTracker

    folder = Path(calibration_dir)
    if not folder.is_dir():
        raise CalibrationError("no such calibration folder", str(folder))
    camera = folder / "camera.json"
    layout = Path(markers) if markers is not None else folder / "markers.json"
    for path, how in ((camera, "calibrate camera"), (layout, "calibrate markers")):
        if not path.is_file():
            raise CalibrationError(f"missing (write it with 'stringfold {how}')", str(path))
    return SheetTracker(camera, layout, record, threshold_rel=threshold_rel,
                        angle_threshold_deg=angle_threshold_deg)


def has_winch_fits(calibration_dir) -> bool:
    """Whether the folder holds spool or tension fits the rig reads (``rig run
    --calibration``; camera and marker files beside them are skipped by the rig)."""
    from stringfold.rig.calibration_files import CalibrationFileError, load_calibration

    try:
        load_calibration(calibration_dir)
    except CalibrationFileError as exc:
        if exc.source == str(calibration_dir) and not exc.field:
            return False  # the folder has no fit (a bad fit file is the rig's error, later)
    return True


class _SeenWatch:
    """The watch as the pace sees it: remembers the frame the pace was handed last."""

    def __init__(self, watch: CameraWatch) -> None:
        self.watch = watch
        self.period_s = watch.period_s
        self.seen: Frame | None = None

    def clock(self) -> float:
        return self.watch.clock()

    def latest(self) -> Frame | None:
        self.seen = self.watch.latest()
        return self.seen


class JournaledPace:
    """The run's ``pace``: a :class:`TrackingPace` on ``watch`` that journals each frame.

    The watch is started and the pace made at the first call (the run's first control
    cycle), so neither a video file's frames nor the pace's patience are spent while the
    rig prepares and homes.

    Parameters
    ----------
    watch : CameraWatch
    schedule : Schedule
    writer : RunWriter or None
        The run's journal row (``event(kind, detail, cycle)``); None: not journaled.
    **pace_kw
        Of :class:`TrackingPace` (``lag_tolerance``, ``deviation_frames``, ``max_hold_s``,
        ``stale_s``, ``min_rate``).

    Attributes
    ----------
    pace : TrackingPace or None
        Once the run started.
    frames : list of dict
        The journaled frames' figures (as in the journal).
    """

    def __init__(self, watch: CameraWatch, schedule, writer=None, **pace_kw) -> None:
        self.watch, self.schedule, self.writer = watch, schedule, writer
        self.pace_kw = pace_kw
        self.pace: TrackingPace | None = None
        self.frames: list[dict] = []
        self.calls = 0
        self._seen: _SeenWatch | None = None
        self._last: Frame | None = None
        self._deviating = 0
        self._t0 = self._seen_ok_s = 0.0

    def __call__(self, schedule_s: float, duration_s: float) -> float:
        if self.pace is None:
            self._seen = _SeenWatch(self.watch)
            self._t0 = self._seen_ok_s = self.watch.clock()
            self.pace = TrackingPace(self._seen, self.schedule, **self.pace_kw)
            self.watch.start()  # after the pace: its first frame is not older than it
        cycle = self.calls  # the row this cycle will be (the pace is asked before it)
        self.calls += 1
        try:
            rate = self.pace(schedule_s, duration_s)
        except RunStopped as exc:
            frame = self._new_frame()
            if frame is not None:
                self._journal(frame, cycle, None, stop=exc.reason)
            if frame is not None and frame.result is not None and frame.result.deviation \
                    and self._deviating >= self.pace.deviation_frames:
                raise SheetDeviates(exc.reason, exc.servo_ids) from None
            raise
        frame = self._new_frame()
        if frame is not None:
            self._journal(frame, cycle, self.pace.history[-1])
        seen = self._seen.seen
        if seen is not None and seen.result is not None:
            self._seen_ok_s = seen.wall_s
        stale_s = self.pace.stale_s
        if seen is not None and seen.result is None and \
                self.watch.clock() - self._seen_ok_s > stale_s:
            # (the pace itself measures from the last frame, which a camera failing every
            # frame keeps new: the run would go on blind at the last rate)
            raise RunStopped(f"the camera has not seen the sheet for {stale_s:g} s "
                             f"({seen.error})", [])
        return rate

    def _new_frame(self) -> Frame | None:
        frame = self._seen.seen if self._seen is not None else None
        if frame is None or frame is self._last:
            return None
        self._last = frame
        if frame.result is not None:
            self._deviating = self._deviating + 1 if frame.result.deviation else 0
        return frame

    def _journal(self, frame: Frame, cycle: int, history, stop: str | None = None) -> None:
        r = frame.result
        rate = t_plan = lag = None
        if history is not None:
            rate, lag = history[2], history[4]
            t_plan = None if lag is None else history[3] + lag
        doc = {"frame": len(self.frames), "time_s": round(frame.wall_s - self._t0, 4),
               "t_plan": _round(t_plan), "t_est": None if r is None else _round(r.t_est),
               "lag": _round(lag), "rate": _round(rate),
               "deviation": None if r is None else bool(r.deviation),
               "by": None if r is None else [k for k, on in (("position", r.by_position),
                                                            ("tilt", r.by_tilt)) if on],
               "max_rel": None if r is None else _round(r.max_rel),
               "rms_rel": None if r is None else _round(r.rms_rel),
               "normal_deg_max": None if r is None else _round(r.normal_deg_max, 2),
               "markers": None if r is None else int(r.matched), "error": frame.error}
        if stop is not None:
            doc["stop"] = stop
        self.frames.append(doc)
        log.debug("frame %d: %s", doc["frame"], doc)
        if self.writer is not None:
            self.writer.event("frame", json.dumps(doc), cycle)

    def stop(self) -> None:
        """Stop the watch (its thread, on the wall clock)."""
        self.watch.stop()


def _round(x, digits: int = 5):
    return None if x is None else round(float(x), digits)
