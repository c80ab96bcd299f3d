# A take's whole body played into an animation app over the VMC protocol (VSeeFace, Warudo, VNyan,
# Blender's VMC4B, Unity's EVMC4U, Unreal's VMC4UE), from a positions file with the whole-body
# points (a BVH clip, a TRC file, or a keypoints CSV: the five effectors then the shoulders,
# elbows, hips, knees...), offline: every stage works on the whole take, then `vmc` plays it at its
# own rate (vmc.speed) while `sink` writes what was sent (joints.csv: the same poses, summary.json).
#   python launch.py graphs/play_vmc.yaml --set source.path=FILE --set sink.dir=DIR
# The app listens on 127.0.0.1:39539 by default; another machine: --set vmc.host=ITS_IP.
# The same node on any graph whose limit filter gives the full body (graphs/video.yaml, a recorded
# video pair) is these lines under `nodes:`:
#   - id: vmc
#     type: vmc_sender
#     params: {host: 127.0.0.1, port: 39539, speed: 1.0}
#     inputs: {body: limits/body}
name: play_vmc
nodes:
  - id: source
    type: positions_source
    params: {path: "", block: 240, speed: 0}
    outputs: {effectors: EffectorFrame, keypoints: KeypointFrame}
  - id: outliers
    type: outlier_filter
    inputs: {keypoints: source/keypoints}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: scaler
    type: scaler
    inputs: {keypoints: outliers/keypoints}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: lengths
    type: length_check
    inputs: {keypoints: scaler/keypoints}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: spline
    type: spline_fitter
    inputs: {keypoints: lengths/keypoints}
    outputs: {keypoints: KeypointFrame, effectors: EffectorFrame}
  - id: ik
    type: ik_solver
    params: {body: full}
    inputs: {keypoints: spline/keypoints}
    outputs: {body: BodyPoseFrame}
  - id: limits
    type: limit_filter
    inputs: {body: ik/body}
    outputs: {body: BodyPoseFrame, checked_body: BodyPoseFrame}
  - id: vmc
    type: vmc_sender
    params: {host: 127.0.0.1, port: 39539, speed: 1.0}
    inputs: {body: limits/body}
  - id: sink
    type: csv_sink
    params: {dir: out/play_vmc}
    inputs:
      body: limits/body
      checked_body: limits/checked_body
      keypoint_flags: lengths/keypoints
      flags: lengths/effectors
