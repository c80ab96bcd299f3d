"""The body: its model (the five end-effectors, characters, limb bases, forward kinematics), the
actor's body estimated from a capture, scaling and retargeting onto a character, the length check,
inverse kinematics and joint limits, foot contacts, the floor and planted feet. Imports
``motion.curves``; never ``capture`` or ``formats``."""
