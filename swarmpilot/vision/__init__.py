"""Circular-pattern detection and camera-ring relative localization (OpenCV)."""
