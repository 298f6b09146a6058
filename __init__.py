"""stringfold: fold curved crease patterns with strings and Dynamixel winches.

After Kilian, Monszpart and Mitra, *String Actuated Curved Folded Surfaces* (ACM TOG 2017).
The subpackages, in the order data flows through them (see the README's Architecture):

``stringfold.planner``
    crease patterns, meshes, the target motion, strings, validated plans and their files
    (pure geometry and numerics; imports none of the others).
``stringfold.firmware_sim``
    emulated Dynamixel servos on a pseudo-terminal or in process, backed by the planner's
    sheet simulation (the far side of the wire; never imports the rig).
``stringfold.rig``
    drives Dynamixel winches along a plan's schedule inside a safety envelope.
``stringfold.calibration``
    spools, thread tension, the camera and sheet tracking (may use the rig and the planner).

Importing this package imports none of them: it is cheap.
"""
from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__: str = _version("stringfold")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
