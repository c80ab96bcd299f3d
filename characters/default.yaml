# The default character (metres). head_height is the head end-effector's height (Y) standing.
head_height: 1.55
shoulder_half_width: 0.18
shoulder_drop: 0.13
hip_half_width: 0.09
hip_drop: 0.62
upper_arm: 0.29
forearm: 0.26
thigh: 0.43
shin: 0.42
