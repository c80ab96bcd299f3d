"""The algorithms of the pipeline: pure functions over numpy arrays, no sockets, no processes.

Modules: body (conventions, character, FK), ik, limits, outliers, scaling, lengths, splines,
filters (baselines), bvh (reading clips), character_bvh (writing the character's BVH),
stereo (calibration and triangulation), markers (detection), synthetic (generated walk and rig).
"""
