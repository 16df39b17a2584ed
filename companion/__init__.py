"""Companion-computer module for vision-based flight through narrow passages.

Implements and extends Kumar, Himanshu, Kandath, Agrawal, "Vision based UAV Navigation through Narrow
Passages": Part 1 (entering, edge/contour detection of the known entrance) and Part 2 (exiting, SIFT
homography against a reference image of the exit), a PID controller and a mission phase machine.
"""

__version__ = "0.1.0"
