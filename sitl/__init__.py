"""Software-in-the-loop world: the paper's box in a room on MuJoCo, a rendered camera, quad dynamics,
proximity aerodynamics, collisions and scenarios.  ``sitl`` never imports the controller or the mission.

Modules: ``scenarios`` (what a flight is), ``layout`` (geometry), ``model`` (MJCF), ``textures``,
``render`` (offscreen camera and sensor model), ``camera`` (exposure, drops, latency queue), ``dynamics``
(flight software), ``aero``, ``truth`` (collisions, clearance, inside/exited), ``world`` (stepping),
``runner`` (lockstep or paced to the wall clock; what vehicles and emulators drive), ``synthetic``
(single-frame test scenes for the vision code), ``bench``.

Importing the package sets ``MUJOCO_GL=egl`` unless it is set (headless rendering; before any of its
modules imports MuJoCo, so import order does not matter inside ``sitl``).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
