"""Drive one Dynamixel winch per string loop over a serial bus (Protocol 2.0).

Uses the planner's schedule types; never imports ``firmware_sim`` outside the tests and
the demo. Nothing here runs yet: the rig arrives with its own issue.
"""
