"""Camera intrinsics and extrinsics, robot-camera calibration, joint offsets, their files."""
