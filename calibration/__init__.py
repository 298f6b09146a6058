"""Calibration of the rig: spools, thread tension, the camera and the sheet's markers.

- :mod:`calibration.spool`, :mod:`calibration.tension`: the fits (radius with thread
  build-up; current -> tension with known weights); :mod:`calibration.winch_calibration`
  runs them on a winch through :class:`rig.motors_bus.MotorsBus`;
- :mod:`calibration.camera`: ChArUco boards and camera intrinsics (``camera.json``);
- :mod:`calibration.markers`: ArUco markers on a plan's sheet (``markers.json``, 1:1 SVG);
- :mod:`calibration.sheet_tracking`: where a photographed sheet is along the plan, and how
  far from it; :mod:`calibration.synthetic_camera` renders views for tests and dry runs;
- :mod:`calibration.commands`: ``stringfold calibrate spool|tension|board|camera|markers|track``.

May use ``rig`` and ``planner``.
"""
