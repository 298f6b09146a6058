"""Calibration of spools, thread tension and the camera that tracks the sheet.

May use ``rig`` and ``planner``. It arrives with its own issue.
"""
