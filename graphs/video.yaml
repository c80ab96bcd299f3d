# Markerless capture from two video files: a person in ordinary clothes -> a character animation.
#   python launch.py graphs/video.yaml --set capture.left=cam01.mp4 --set capture.right=cam02.mp4 \
#       --set triangulate.calibration=calib.yaml
# The Pose2Sim demo's calibration in the conventions' format (its cam01/cam02 videos are 1080 px
# wide, calibrated at 1088: the sensor's top-left window):
#   python -m tools.calibrate import --from qualisys Calib.qca.txt --cameras cam01,cam02 \
#       --image-size cam01=1080x1920 --image-size cam02=1080x1920 --crop topleft --out calib.yaml
# A calibration with more cameras: --set triangulate.cameras=[cam01,cam02] picks the pair; or every
# camera, the videos named after the calibration's cameras (or --set capture.cameras=[...]):
#   python launch.py graphs/video.yaml --set capture.videos=[cam1.mp4,cam2.mp4,cam3.mp4,cam4.mp4] \
#       --set triangulate.calibration=calib.yaml
# One MediaPipe Pose detector per camera, each its own process (both cores busy), joined by frame
# index in triangulate; then the offline pipeline on the whole body (the full-body skeleton and a
# humanoid BVH; graphs/video_seed.yaml is the same on the seed's 15-DOF body). Outputs in out/video/:
# motion.bvh, the CSVs,
# video.mp4 (every camera's image with its detected keypoints beside the character), the plots
# and report.html (per effector: frames missing and why).
name: video
# {camera}: each camera of the capture (left and right, or one per file of capture.videos): one
# detector node per camera, and one triangulate input each (the graph loader expands them; --check
# shows the nodes made).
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
    # head, hands, shoulders and elbows holding its bone lengths (hold_bone_lengths, the node's default: their depth
    # where the two cameras face each other); a head, foot, hip or knee the gates refused let
    # back in where its track and bones say it is right (rescue_by_track: two cameras); a hand one view
    # puts on the other arm refused (refuse_other_hand: two cameras; bench/RESULTS.md "The hands: a wrist
    # on the other arm refused at the triangulate stage"); in the hold a shoulder's, elbow's, hip's or knee's
    # views weigh alike (hold_score_floor 1: by their geometry, not the detector's score) where their plain
    # DLT keeps the point's bones within 5 % of the take's (hold_floor_bone_tolerance; chosen on the walk,
    # the dance held out: the same section).
    params: {calibration: calib.yaml, detector: pose, max_reprojection_px: 15.0, max_epipolar_px: 30.0,
             left_right_window: 0, hold_bone_lengths: true, rescue_by_track: true, refuse_other_hand: true,
             hold_score_floor: 1.0, hold_floor_bone_tolerance: 0.05}
    inputs: {"{camera}": "pose_{camera}/keypoints"}
    outputs: {effectors: EffectorFrame, keypoints: KeypointFrame, detections: PoseDetections,
              views: ViewDetections}
  # The whole body (the default): the five effectors and the shoulders, elbows, hips, knees, nose and
  # ears travel together as keypoints; each stage publishes their five on `effectors` too.
  - id: outliers
    type: outlier_filter
    inputs: {keypoints: triangulate/keypoints}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: scaler
    type: scaler
    # the cameras' world seldom has the person facing +Z; the body model needs it (conventions)
    params: {heading: auto}
    inputs: {keypoints: outliers/keypoints}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: lengths
    type: length_check
    # facing_widths: hips crossed against the facing from the nose and ears are rejected (a back view
    # crossing the hips alone; the rendered dance's cam2+cam3, bench/RESULTS.md "Back views' left and right"),
    # and a hip width off its length is judged by the same facing (kept within facing_width_deg, 45, of the
    # person's left: the hips' width is shorter than two landmarks' scatter; bench/RESULTS.md "Coverage:
    # what the stages threw away (issue #25)"); a width (shoulders, hips) is off only beyond 6 cm as well
    # (width_tolerance_m: two landmarks' scatter; chosen on the dance, the walk held out: bench/RESULTS.md
    # "Against the truth: widths by two landmarks' scatter, twists set at their range's end (issue #25)")
    params: {facing_widths: true, width_tolerance_m: 0.06}
    inputs: {keypoints: scaler/keypoints}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: spline
    type: spline_fitter
    # A 4.5 Hz cut-off, not GCV: a detector's error is correlated from frame to frame, which GCV
    # takes for motion (its choice: 7.4 Hz, median; the character's jitter 1.5x the truth's on the walk);
    # chosen on the rendered walk, the dance held out (bench/RESULTS.md "Smooth without lag").
    # robust_k 0.7: Huber weights, a sample far off the fit counts less (the detector's error is heavy-tailed);
    # chosen on the rendered dance, the walk held out (bench/RESULTS.md "Jitter: the spline's robust weights");
    # where far samples crowd and the weighted fit leaves least squares' by > 4 sigmas (a long wrong run) the
    # weights stay 1 (motion.curves.splines; bench/RESULTS.md "The hands: the robust spline beside a long wrong run").
    params: {max_gap_s: 0.5, cutoff_hz: 4.5, robust_k: 0.7}
    inputs: {keypoints: lengths/keypoints}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: ik
    type: ik_solver
    # body: full (the default with keypoints in): the full-body skeleton (graphs/video_seed.yaml: the seed's)
    params: {body: full}
    inputs: {keypoints: spline/keypoints}
    outputs: {body: BodyPoseFrame}
  - id: limits
    type: limit_filter
    # an elbow or knee more than 20 deg past its range is a bend the IK took the wrong way round: rejected
    # and re-fitted from its neighbours, not clamped (chosen on the rendered dance, bench/RESULTS.md
    # "Elbow flexion and trunk twist against the truth"; the node's default is 30)
    params: {hinge_clamp_deg: 20.0}
    inputs: {body: ik/body}
    outputs: {body: BodyPoseFrame, checked_body: BodyPoseFrame}
  - id: renderer
    type: renderer
    params: {out_dir: out/video, image_height: 480}
    inputs:
      body: limits/body
      checked_body: limits/checked_body
      keypoint_flags: lengths/keypoints
      flags: lengths/effectors
      raw: triangulate/effectors
      fitted: spline/effectors
      pose: triangulate/detections
      # every camera's image and its detections: the video's tiles, the report's per-camera figures
      "view_{camera}": "capture/preview_{camera}"
      views: triangulate/views
