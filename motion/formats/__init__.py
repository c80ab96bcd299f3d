"""Motion files as text: BVH clips of the common rigs read into the world frame, the character's BVH
written, the CSV tables of positions and joint angles. Imports ``motion.body`` and
``motion.curves``; never ``capture``."""
