"""Curves over time: checked tracks, B-spline fitting and its live form, gross outliers, baseline
smoothers and the benchmark's noise model. Knows nothing of bodies or cameras; imports no other
room of ``motion``."""
