# The positions pipeline in its live form: one frame per message from the source, and every stage
# emits each frame as soon as it can (outliers, spline and limits with a fixed lag, the scaler
# after a warm-up, IK frame by frame). Same files out as positions.yaml; latency about 0.6 s.
#   python launch.py graphs/positions_live.yaml --set source.path=FILE --set sink.dir=DIR
# A character other than characters/default.yaml goes on every node that has a `character`:
#   --set scaler.character=C.yaml --set lengths.character=C.yaml --set ik.character=C.yaml --set sink.character=C.yaml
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
    params: {live: true}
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
