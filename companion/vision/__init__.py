"""Perception of the entrance: Part 1 (contour detector) and Part 2 (homography locator)."""

from companion.vision.observation import WindowObservation, WindowPose

__all__ = ["WindowObservation", "WindowPose", "WindowDetector", "HomographyLocator"]


def __getattr__(name: str):  # lazy: importing the package does not load OpenCV
    if name == "WindowDetector":
        from companion.vision.detector import WindowDetector

        return WindowDetector
    if name == "HomographyLocator":
        from companion.vision.homography import HomographyLocator

        return HomographyLocator
    raise AttributeError(name)
