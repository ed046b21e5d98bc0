"""Marker detection: the RoboEye pipeline, an OpenCV backend, dictionaries, poses.

Public entry points: `MarkerDetector` (detector.py), `load_dictionary` (dictionary.py),
`marker_pose_world` (pose.py). Heavy work happens on call, not on import.
"""
