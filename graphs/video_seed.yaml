# graphs/video.yaml on the seed's body (body: seed): the five end-effectors alone through the
# pipeline onto the paper's 15-DOF body (no torso; its BVH, figures and speed as before the full
# body, bench/RESULTS.md), for comparison and for characters made for that body.
#   python launch.py graphs/video_seed.yaml --set capture.left=cam01.mp4 --set capture.right=cam02.mp4 \
#       --set triangulate.calibration=calib.yaml
# The Pose2Sim demo's calibration in the conventions' format (its cam01/cam02 videos are 1080 px
# wide, calibrated at 1088: the sensor's top-left window):
#   python -m tools.calibrate import --from qualisys Calib.qca.txt --cameras cam01,cam02 \
#       --image-size cam01=1080x1920 --image-size cam02=1080x1920 --crop topleft --out calib.yaml
# A calibration with more cameras: --set triangulate.cameras=[cam01,cam02] picks the pair, or
# --set capture.videos=[cam01.mp4,cam02.mp4,cam03.mp4] uses every camera (graphs/video.yaml).
# One MediaPipe Pose detector per camera, each its own process (both cores busy), joined by frame
# index in triangulate; then the offline pipeline. Outputs in out/video/: motion.bvh, the CSVs,
# video.mp4 (every camera's image with its detected keypoints beside the character), the plots
# and report.html (per effector: frames missing and why).
name: video_seed
# {camera}: each camera of the capture (left and right, or one per file of capture.videos), as in
# graphs/video.yaml
each: {camera: capture}
nodes:
  - id: capture
    type: stereo_capture
    params: {source: video, left: left.mp4, right: right.mp4, preview_height: 480}
    # preview_{camera}: each camera's image 480 px high, the renderer's tiles
    outputs: {"{camera}": CameraFrame, "preview_{camera}": CameraFrame, preview: StereoFrame}
  - id: pose_{camera}
    type: pose_detector
    params: {camera: "{camera}"}
    inputs: {image: "capture/{camera}"}
    outputs: {keypoints: CameraKeypoints}
  - id: triangulate
    type: triangulate
    # Body keypoints are a few px off each other in two views of a 1920 px image (the detector's
    # own scatter, not the calibration's): the marker defaults (3 and 4 px) would reject most.
    # A recorded take: the left/right labels decided over all of it (left_right_window 0), and the
    # head and hands holding its bone lengths (hold_bone_lengths, the node's default: their depth
    # where the two cameras face each other).
    params: {calibration: calib.yaml, detector: pose, max_reprojection_px: 15.0, max_epipolar_px: 30.0,
             left_right_window: 0, hold_bone_lengths: true}
    inputs: {"{camera}": "pose_{camera}/keypoints"}
    outputs: {effectors: EffectorFrame, detections: PoseDetections, views: ViewDetections}
  - id: outliers
    type: outlier_filter
    inputs: {effectors: triangulate/effectors}
    outputs: {effectors: EffectorFrame}
  - id: scaler
    type: scaler
    # the cameras' world seldom has the person facing +Z; the body model needs it (conventions)
    params: {heading: auto}
    inputs: {effectors: outliers/effectors}
    outputs: {effectors: EffectorFrame}
  - id: lengths
    type: length_check
    inputs: {effectors: scaler/effectors}
    outputs: {effectors: EffectorFrame}
  - id: spline
    type: spline_fitter
    params: {max_gap_s: 0.5}
    inputs: {effectors: lengths/effectors}
    outputs: {effectors: EffectorFrame}
  - id: ik
    type: ik_solver
    inputs: {effectors: spline/effectors}
    outputs: {joints: JointFrame}
  - id: limits
    type: limit_filter
    inputs: {joints: ik/joints}
    outputs: {joints: JointFrame, checked: JointFrame}
  - id: renderer
    type: renderer
    params: {out_dir: out/video_seed, image_height: 480}
    inputs:
      joints: limits/joints
      checked: limits/checked
      flags: lengths/effectors
      raw: triangulate/effectors
      fitted: spline/effectors
      pose: triangulate/detections
      # every camera's image and its detections: the video's tiles, the report's per-camera figures
      "view_{camera}": "capture/preview_{camera}"
      views: triangulate/views
