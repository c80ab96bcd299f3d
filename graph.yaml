# The seed's whole pipeline: two cameras watching a person -> character animation.
# Runs with no file from outside: the synthetic capture renders the project's own generated walk.
#   python launch.py            (this graph; outputs in out/)
name: seed
nodes:
  - id: capture
    type: stereo_capture
    params:
      source: synthetic
      duration_s: 6.0          # the walkway the rig sees is about 6 m long
      fps: 30
      noise_sigma: 2.0
      occluders: 0
      calibration_out: out/calib.yaml
    outputs:
      frames: StereoFrame
      truth: EffectorFrame
      truth_joints: JointFrame
  - id: triangulate
    type: triangulate
    params: {calibration: out/calib.yaml, detector: color}
    inputs: {frames: capture/frames}
    outputs: {effectors: EffectorFrame, detections: StereoDetections}
  - id: outliers
    type: outlier_filter
    inputs: {effectors: triangulate/effectors}
    outputs: {effectors: EffectorFrame}
  - id: scaler
    type: scaler
    # auto: the actor's body estimated from the capture (motion.body.actor), used by every later stage
    # and written as out/actor.yaml; or a character YAML to retarget onto (retarget: limbs)
    params: {character: auto}
    inputs: {effectors: outliers/effectors}
    outputs: {effectors: EffectorFrame}
  - id: lengths
    type: length_check
    inputs: {effectors: scaler/effectors}
    outputs: {effectors: EffectorFrame}
  - id: spline
    type: spline_fitter
    # a swinging hand hides behind the hip from both front cameras for up to ~0.45 s a stride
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
    params: {out_dir: out}
    inputs:
      joints: limits/joints
      checked: limits/checked
      flags: lengths/effectors
      raw: triangulate/effectors
      fitted: spline/effectors
      frames: capture/frames
      detections: triangulate/detections
      truth: capture/truth
      truth_joints: capture/truth_joints
