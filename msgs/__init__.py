"""Typed messages and their one codec (wire frames, JSON for MCAP, schema fingerprints)."""
from .codec import decode, encode, from_json, json_schema, pack_frames, peek_stamp, to_json, topic_frame, unpack_frames
from .schema import ArrayField, Message, MessageError, ScalarField
from .types import (MESSAGE_TYPES, BodyPoseFrame, CameraFrame, CameraKeypoints, EffectorFrame, EndOfStream, Flag, JointFrame,
                    KeypointFrame, PoseDetections, StereoDetections, StereoFrame, ViewDetections)

__all__ = [
    "decode", "encode", "from_json", "json_schema", "pack_frames", "peek_stamp", "to_json", "topic_frame", "unpack_frames",
    "ArrayField", "Message", "MessageError", "ScalarField",
    "MESSAGE_TYPES", "BodyPoseFrame", "CameraFrame", "CameraKeypoints", "EffectorFrame", "EndOfStream", "Flag", "JointFrame",
    "KeypointFrame", "PoseDetections", "StereoDetections", "StereoFrame", "ViewDetections",
]
