"""Fleet use of the planners: tolerant goals, via points, poses and their wire forms (Nav2,
VDA 5050), and exact cost matrices. Pure functions on top of ``planners.runner``."""
