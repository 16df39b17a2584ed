"""Software-in-the-loop world: the paper's box in a room on MuJoCo, a rendered camera, quad dynamics,
proximity aerodynamics, collisions and scenarios.  ``sitl`` never imports the controller or the mission.
"""
