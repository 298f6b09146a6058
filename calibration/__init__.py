"""Calibration of the rig: spools, thread tension, the camera and the sheet's markers.

- :mod:`calibration.spool`, :mod:`calibration.tension`: the fits (radius with thread
  build-up; current -> tension with known weights); :mod:`calibration.winch_calibration`
  runs them on a winch through :class:`rig.motors_bus.MotorsBus`;
- :mod:`calibration.camera_model`: the camera's intrinsics and lens distortion
  (``camera.json``); :mod:`calibration.charuco_calibration`: ChArUco boards (printable
  PNG) and calibrating the camera from photos of one;
- :mod:`calibration.marker_layout`: the ArUco markers on a plan's sheet (``markers.json``,
  1:1 SVG) and where they are on a posed sheet; :mod:`calibration.marker_placement`: where
  they go (on the panels, off the creases, apart);
- :mod:`calibration.marker_detection`: the markers found in an image and each one's own
  pose; :mod:`calibration.pose_fitting`: one pose of the plan fitted to them (rigid fit,
  robust refinement, residuals); :mod:`calibration.sheet_tracking`: where a photographed
  sheet is along the plan, and how far from it;
- :mod:`calibration.closed_loop`: a camera pacing a rig run by where it sees the sheet;
  :mod:`calibration.synthetic_camera` renders views for tests and dry runs;
- :mod:`calibration.commands`: ``stringfold calibrate spool|tension|board|camera|markers|track``;
- shared: :mod:`calibration.errors` (:class:`CalibrationError`, :class:`TrackingError`,
  both :class:`stringfold.planner.InputError`), :mod:`calibration.schemas` (the files'
  JSON Schemas, reading them), :mod:`calibration.aruco_dictionaries`,
  :mod:`calibration.images`.

May use ``stringfold.rig`` and ``stringfold.planner`` (its public API); never
``stringfold.firmware_sim`` (the tests use it as the hardware).
"""
