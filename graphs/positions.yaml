# The seed's motion pipeline from a positions file (CSV with the paper's columns, or a BVH clip).
#   python launch.py graphs/positions.yaml --set source.path=FILE --set sink.dir=DIR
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
