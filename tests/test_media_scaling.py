"""media.scaling: previews and kept frames scaled to a height, never enlarged; and a node spec's fields
(nodes.common.spec_field) as the capture and triangulate nodes read their outputs and inputs from them."""
from __future__ import annotations

import cv2
import numpy as np

from media.scaling import at_most_height


def test_an_image_is_scaled_down_to_a_height_its_aspect_kept_never_up():
    img = np.random.default_rng(0).integers(0, 255, (1920, 1080, 3), np.uint8)
    small = at_most_height(img, 480)
    assert small.shape == (480, 270, 3)
    np.testing.assert_array_equal(small, cv2.resize(img, (270, 480), interpolation=cv2.INTER_AREA))
    assert at_most_height(img, 1920) is img and at_most_height(img, 4000) is img
    thin = np.zeros((1000, 3, 3), np.uint8)
    assert at_most_height(thin, 100).shape[1] == 1 and at_most_height(thin, 100, min_width=2).shape[1] == 2


def test_a_node_specs_fields_from_a_graph_node_a_dict_or_none():
    from types import SimpleNamespace

    from nodes.common import spec_field, wired_inputs

    node = SimpleNamespace(params={"detector": "pose"}, inputs={"cam1": "a", "cam2": "b"})
    assert spec_field(node, "params") == {"detector": "pose"} and list(spec_field(node, "inputs")) == ["cam1", "cam2"]
    assert spec_field({"params": {"x": 1}}, "params") == {"x": 1} and spec_field({"params": None}, "params") == {}
    assert spec_field(None, "inputs") == {} and spec_field(SimpleNamespace(), "inputs") == {}
    assert wired_inputs(node) == {"cam1", "cam2"} and wired_inputs(None) == set()
