"""The paper's mathematics as pure numpy functions (no I/O, no clocks, no sockets).

Frames: the paper's planar world frame, read as local ENU (x east, y north, angles
counter-clockwise from +x; NOTES P1). Units are SI throughout; names carry them.
"""
