# The live graph with nothing held back by design: graphs/live_pose.yaml's nodes and wiring, each stage
# deciding a frame as it comes (the character's lowest delay, a little more jitter):
#   python launch.py graphs/live_fast.yaml --set capture.left=0 --set capture.right=1 \
#       --set triangulate.calibration=calib.yaml
# Against graphs/live_pose.yaml (which holds each frame 200-233 ms of the stream: the outlier stage's
# settle, the spline one frame late, the limit stage's lag_s):
# - outliers: each frame judged on arrival from the 0.5 s before it (settle 0, stride 1; causal:
#   a burst at the newest end against the line through the frames before it);
# - spline: the lagged spline with no lag (lag_s 0): the fit's newest end, at 6 Hz (4.5 in live_pose;
#   chosen on the walk); nearer the truth at the same instant than every One Euro setting of no more
#   jitter (bench/RESULTS.md "Live: the fast graph (issue #28)");
# - limits: no lag (lag_s 0): a rejected limb set at the nearest pose its range allows (nearest), the
#   joints under it keeping the IK's world rotations: it stays at its keypoints, where held at its last
#   kept angles it was left behind as the body moved on;
# - every stage skips a frame more than 0.1 s behind a newer one already waiting (max_lag_s; 0.25 s
#   in live_pose): on a loaded machine a stage catches up within 3 frames.
# Measured against graphs/live_pose.yaml in the same runs: bench/RESULTS.md "Live: the fast graph (issue #28)".
# Each detector takes the newest image of its camera (`latest`: a detector slower than the camera
# drops old frames instead of queueing them). Two detectors of the same speed mostly take the same
# frames (the demo at 60 fps on a loaded 2-core machine: ~50 of 100 frames each, ~40 pairs); the
# others have no partner: triangulate pairs by frame index, publishes a frame seen by one camera
# only as missing and counts it ("no partner frame" in the log and the report). Triangulate decides
# left and right over its last 30 frames and, once each bone has been seen whole in 30 frames,
# holds the head, hands, shoulders and elbows to those head-to-shoulder and arm lengths
# (hold_bone_lengths, bone_warmup).
# `vmc` sends every pose to an animation app (VSeeFace, Warudo, VNyan, Blender's VMC4B, EVMC4U) as the
# VMC protocol on 127.0.0.1:39539 (--set vmc.host=IP --set vmc.port=N); no app listening costs nothing.
# `view` serves the character beside the camera images on http://127.0.0.1:8090/ as the take runs.
# Ctrl-C ends the take; the renderer writes out/live/.
# Three or more cameras: --set capture.devices=[0,1,2] (named cam1 .. camN, or capture.cameras=[...]
# after the calibration's cameras); one detector each ({camera} below, expanded by the graph loader).
name: live_fast
each: {camera: capture}
nodes:
  - id: capture
    type: stereo_capture
    params: {source: camera, left: "0", right: "1", fps: 30, preview_height: 480}
    outputs: {"{camera}": CameraFrame, preview: StereoFrame}
  - id: pose_{camera}
    type: pose_detector
    params: {camera: "{camera}"}
    inputs:
      image: {source: "capture/{camera}", mode: latest, queue: 1}
    outputs: {keypoints: CameraKeypoints}
  - id: triangulate
    type: triangulate
    params: {calibration: calib.yaml, detector: pose, max_reprojection_px: 15.0, max_epipolar_px: 30.0}
    # every stage skips a frame more than 0.1 s behind a newer one already waiting (max_lag_s, while
    # the cameras run; bench/RESULTS.md "Live: a bounded delay")
    inputs: {"{camera}": {source: "pose_{camera}/keypoints", max_lag_s: 0.1}}
    outputs: {effectors: EffectorFrame, keypoints: KeypointFrame, detections: PoseDetections}
  # The whole body, as graphs/video.yaml: the keypoints through every stage, their five on `effectors`.
  - id: outliers
    type: outlier_filter
    # each frame judged as it comes, from the 0.5 s before it (the cost of live_pose's 1 s every 2nd frame)
    params: {live: true, max_burst: 2, stride: 1, settle: 0, window_s: 0.5}
    inputs: {keypoints: {source: triangulate/keypoints, max_lag_s: 0.1}}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: scaler
    type: scaler
    # the warm-up measures the actor and the full body's bone lengths, then fixes them; the hips and knees
    # moved to the joints' centres (joint_centres auto, as every graph: a hip whose knee is missing moved by
    # the stream's thigh, a knee whose ankle is missing along the shin before; the walk's knees 52 / 52 -> 43 / 45 mm:
    # bench/RESULTS.md "Live: the joint centres in the fast graph (issue #28)")
    params: {live: true, warmup_s: 2.0, heading: auto}
    inputs: {keypoints: {source: outliers/keypoints, max_lag_s: 0.1}}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: lengths
    type: length_check
    # as graphs/video.yaml: a hip width off its length judged by the facing from the nose and ears (kept
    # within 45 degrees of the person's left), crossed hips rejected; per frame, so live as offline. Without
    # it a fifth of the walk's frames lost their hips and, past the IK's 0.1 s hold, their pose (replayed:
    # 67 -> 74 % of the frames with a pose, error unchanged; bench/RESULTS.md "Live: the live stages against
    # offline (issue #28)"); a width off only beyond 6 cm as well (width_tolerance_m, as graphs/video.yaml)
    params: {facing_widths: true, width_tolerance_m: 0.06}
    inputs: {keypoints: {source: scaler/keypoints, max_lag_s: 0.1}}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: spline
    type: spline_fitter
    # the lagged spline at its newest end: no frame waits for the next (lag_s 0, lag_frames 0); 6 Hz:
    # on the walk every frame 29 mm against 30 at 4.5 Hz (the dance held out)
    params: {live: true, live_filter: spline, lag_s: 0.0, lag_frames: 0, cutoff_hz: 6.0, pass_short: true}
    inputs: {keypoints: {source: lengths/keypoints, max_lag_s: 0.1}}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: ik
    type: ik_solver
    params: {live: true, body: full}
    inputs: {keypoints: {source: spline/keypoints, max_lag_s: 0.1}}
    outputs: {body: BodyPoseFrame}
  - id: limits
    type: limit_filter
    # no lag: a rejected limb at the nearest pose its range allows, not held (nearest; on the walk the
    # right hand's p95 213 -> 138 mm; bench/RESULTS.md "Live: a no-lag limit stage that keeps the limb
    # near its keypoints (issue #28)")
    params: {live: true, lag_s: 0.0, nearest: true}
    inputs: {body: {source: ik/body, max_lag_s: 0.1}}
    outputs: {body: BodyPoseFrame, checked_body: BodyPoseFrame}
  - id: vmc
    type: vmc_sender
    params: {host: 127.0.0.1, port: 39539}
    # the newest poses: a sender that falls behind drops old ones instead of holding the graph back
    inputs:
      body: {source: limits/body, mode: latest, queue: 4}
  # the character beside the camera images as the take runs: open http://127.0.0.1:8090/ (the log
  # says the URL; --set view.port=N, a port taken: any free one)
  - id: view
    type: live_view
    params: {port: 8090}
    inputs:
      body: {source: limits/body, mode: latest, queue: 2}
      frames: {source: capture/preview, mode: latest, queue: 4}
  - id: renderer
    type: renderer
    params: {out_dir: out/live, image_height: 480}
    inputs:
      body: limits/body
      checked_body: limits/checked_body
      keypoint_flags: lengths/keypoints
      flags: lengths/effectors
      raw: triangulate/effectors
      fitted: spline/effectors
      frames: {source: capture/preview, mode: latest, queue: 4}
      pose: triangulate/detections
