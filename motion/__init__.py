"""The algorithms of the pipeline: pure functions over numpy arrays, no sockets, no processes.

Modules: body (conventions, character, FK), actor (the actor's body from the tracks), retarget
(actor -> character), ik, limits (and the limit filter's average-and-refit), outliers, scaling,
lengths (check and clamp), splines, filters (baselines), bvh (reading clips of the common rigs),
character_bvh (writing the character's BVH), stereo (the two-camera calibration and
triangulation), multiview (N cameras: CameraGroup, weighted DLT, left/right swaps),
calibration_formats (Qualisys QCA, Pose2Sim TOML), markers (colour/ArUco detection), pose (body
keypoints, MediaPipe), synthetic (generated walk and rig).
"""
