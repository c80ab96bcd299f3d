# The seed's motion pipeline from a positions file (CSV with the paper's columns, or a BVH clip),
# offline: each stage works on the whole clip at its end of stream (the result does not depend on
# source.block). For the live form of every stage see positions_live.yaml.
#   python launch.py graphs/positions.yaml --set source.path=FILE --set sink.dir=DIR
# Every `character` is `auto` (the node default): the scaler estimates the actor's body from the
# tracks (motion.body.actor) and the later stages use it from the messages; sink.dir gets actor.yaml.
# Onto a character of your own (retargeted limb by limb; scaler.retarget=head_height: the seed's
# pure scaling):  --set scaler.character=C.yaml  (the later stages take it from the messages)
name: positions
nodes:
  - id: source
    type: positions_source
    params: {path: "", block: 240, speed: 0}
    outputs: {effectors: EffectorFrame}
  - id: outliers
    type: outlier_filter
    inputs: {effectors: source/effectors}
    outputs: {effectors: EffectorFrame}
  - id: scaler
    type: scaler
    params: {character: auto}
    inputs: {effectors: outliers/effectors}
    outputs: {effectors: EffectorFrame}
  - id: lengths
    type: length_check
    inputs: {effectors: scaler/effectors}
    outputs: {effectors: EffectorFrame}
  - id: spline
    type: spline_fitter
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
  - id: sink
    type: csv_sink
    params: {dir: out/positions}
    inputs:
      joints: limits/joints
      flags: lengths/effectors
      checked: limits/checked
