"""Node types: one short module each (parameters, decode -> motion.* -> publish).

`NODE_TYPES` maps a graph's `type:` to its class; classes are imported when first asked for, so
checking a graph does not load what it does not use. The runtime (bus.graph) knows no node type:
it finds this mapping through the entry-point group `mocap_curves.node_types` that pyproject.toml
declares (`mocap-curves = "nodes:NODE_TYPES"`), beside any other package's.
"""
from __future__ import annotations

import importlib

NODE_TYPES = {
    "stereo_capture": "nodes.stereo_capture:StereoCapture",
    "triangulate": "nodes.triangulate:Triangulate",
    "outlier_filter": "nodes.outlier_filter:OutlierFilter",
    "scaler": "nodes.scaler:Scaler",
    "length_check": "nodes.length_check:LengthCheck",
    "spline_fitter": "nodes.spline_fitter:SplineFitter",
    "ik_solver": "nodes.ik_solver:IkSolver",
    "limit_filter": "nodes.limit_filter:LimitFilter",
    "renderer": "nodes.renderer:Renderer",
    "positions_source": "nodes.positions_source:PositionsSource",
    "csv_sink": "nodes.csv_sink:CsvSink",
    "smoother": "nodes.smoother:Smoother",
    "recorder": "bus.record:Recorder",
    "pose_detector": "nodes.pose_detector:PoseDetectorNode",
    "vmc_sender": "nodes.vmc_sender:VmcSender",
    "live_view": "nodes.live_view:LiveView",
}


def node_class(type_name: str):
    """The class of one of this project's node types; KeyError naming the known types when there is none."""
    target = NODE_TYPES.get(type_name)
    if target is None:
        raise KeyError(f"unknown node type {type_name!r} (known: {sorted(NODE_TYPES)})")
    module, _, cls = target.partition(":")
    return getattr(importlib.import_module(module), cls)
