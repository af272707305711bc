"""The zenoh robot bridge: the executive drives a robot that runs in another process.

``messages`` and ``keys`` are the protocol (docs/protocol.md), ``link`` opens zenoh sessions,
``server`` is the robot side for any in-process robot (the sim serves through it), ``client`` is
the executive side (a :class:`~handloop.executive.robot.Robot` over zenoh), ``camera`` the camera
images and calibration over zenoh.
"""
