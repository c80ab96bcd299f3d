# The positions pipeline in its live form: one frame per message from the source, and every stage
# emits each frame as soon as it can (outliers, spline and limits with a fixed lag, the scaler
# after a warm-up, IK frame by frame). Same files out as positions.yaml; latency about 0.6 s.
#   python launch.py graphs/positions_live.yaml --set source.path=FILE --set sink.dir=DIR
# Every `character` is `auto` (the node default): the scaler estimates the actor's body from the
# tracks (motion.body.actor) and the later stages use it from the messages; sink.dir gets actor.yaml.
# Onto a character of your own (retargeted limb by limb; scaler.retarget=head_height: the seed's
# pure scaling):  --set scaler.character=C.yaml  (the later stages take it from the messages)
name: positions_live
nodes:
  - id: source
    type: positions_source
    params: {path: "", block: 1, speed: 0}
    outputs: {effectors: EffectorFrame}
  - id: outliers
    type: outlier_filter
    params: {live: true}
    inputs: {effectors: source/effectors}
    outputs: {effectors: EffectorFrame}
  - id: scaler
    type: scaler
    params: {live: true, character: auto}
    inputs: {effectors: outliers/effectors}
    outputs: {effectors: EffectorFrame}
  - id: lengths
    type: length_check
    inputs: {effectors: scaler/effectors}
    outputs: {effectors: EffectorFrame}
  - id: spline
    type: spline_fitter
    params: {live: true}
    inputs: {effectors: lengths/effectors}
    outputs: {effectors: EffectorFrame}
  - id: ik
    type: ik_solver
    params: {live: true}
    inputs: {effectors: spline/effectors}
    outputs: {joints: JointFrame}
  - id: limits
    type: limit_filter
    params: {live: true}
    inputs: {joints: ik/joints}
    outputs: {joints: JointFrame, checked: JointFrame}
  - id: sink
    type: csv_sink
    params: {dir: out/positions}
    inputs:
      joints: limits/joints
      flags: lengths/effectors
      checked: limits/checked
