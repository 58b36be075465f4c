"""muav_core: the mathematics of cooperative bistatic tracking by a team of MUAVs.

Models (measurement, motion, vehicle), the EKF tracker, the three costs of
Casbeer, Zhan & Swindlehurst, the planners and the in-process simulation.
Nothing here reads a clock or touches a socket: time is always passed in.
"""

__version__ = "0.1.0"
