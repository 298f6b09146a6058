"""Byte-exact Dynamixel Protocol 2.0 servo emulator on a pseudo-terminal.

The far side of the wire: it may use ``planner`` as its plant, never ``rig``. Its control
tables are its own data, kept independent of the rig's. It arrives with its own issue.
"""
