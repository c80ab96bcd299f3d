"""Drawing and file output of the renderer: skeleton video, curve plots, HTML/terminal report.

Functions take whole clips of numpy arrays (``motion.body.model`` column conventions) and write files;
they import ``motion``, cv2 and matplotlib (Agg, without pyplot), never bus/msgs/nodes.
Modules: video (skeleton frames, detections, MP4), plots (effector and joint curves as PNG),
report (summary as HTML and text).
"""
