# Live capture from two cameras (or one side-by-side device): every stage in its live form.
#   python launch.py graphs/live_camera.yaml --set capture.left=0 --set capture.right=1 \
#       --set triangulate.calibration=calib.yaml
# Ctrl-C ends the take: every node flushes and the renderer writes out/live/.
# Markers: colour (default) or --set triangulate.detector=aruco. No markers (body keypoints, one
# detector process per camera): graphs/live_pose.yaml, the same stages after triangulate.
name: live_camera
nodes:
  - id: capture
    type: stereo_capture
    params: {source: camera, left: "0", right: "1", fps: 30}
    outputs: {frames: StereoFrame}
  - id: triangulate
    type: triangulate
    params: {calibration: calib.yaml}
    inputs:
      frames: {source: capture/frames, mode: latest, queue: 2}   # a slow detector drops old pairs
    outputs: {effectors: EffectorFrame, detections: StereoDetections}
  - id: outliers
    type: outlier_filter
    params: {live: true}
    inputs: {effectors: triangulate/effectors}
    outputs: {effectors: EffectorFrame}
  - id: scaler
    type: scaler
    params: {live: true, warmup_s: 2.0}
    inputs: {effectors: outliers/effectors}
    outputs: {effectors: EffectorFrame}
  - id: lengths
    type: length_check
    inputs: {effectors: scaler/effectors}
    outputs: {effectors: EffectorFrame}
  - id: spline
    type: spline_fitter
    params: {live: true, lag_s: 0.2, cutoff_hz: 6.0}
    inputs: {effectors: lengths/effectors}
    outputs: {effectors: EffectorFrame}
  - id: ik
    type: ik_solver
    inputs: {effectors: spline/effectors}
    outputs: {joints: JointFrame}
  - id: limits
    type: limit_filter
    params: {live: true}
    inputs: {joints: ik/joints}
    outputs: {joints: JointFrame, checked: JointFrame}
  - id: renderer
    type: renderer
    params: {out_dir: out/live}
    inputs:
      joints: limits/joints
      checked: limits/checked
      flags: lengths/effectors
      raw: triangulate/effectors
      fitted: spline/effectors
      detections: triangulate/detections
