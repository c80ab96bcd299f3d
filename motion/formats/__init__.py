"""Motion files as text: BVH clips of the common rigs read into the world frame, the character's BVH
written, the CSV tables of positions and joint angles, TRC marker files (OpenSim, Pose2Sim), and the
whole body's named points those inputs carry (keypoints). Imports ``motion.body`` and
``motion.curves``; never ``capture``."""
