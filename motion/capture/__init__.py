"""Cameras and what they see: calibration of 2..N cameras and the world's placement, the readers of
calibrations users already have, markers and body keypoints found in images, triangulation and
left/right confusion, the synthetic rig. Imports ``motion.body`` and ``motion.curves``; never
``formats``."""
