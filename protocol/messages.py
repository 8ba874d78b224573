"""Every message type of pcvr's runtime, as frozen dataclasses: the body of an :class:`Envelope`.
The one import point (``from protocol import messages as M``): the classes live in
``protocol.messages_runtime`` (between pcvr's processes) and ``protocol.messages_api`` (the public
socket API's requests), the registry, encoding and array helpers in ``protocol.message_codec``.

Why dataclasses and not free dicts: the field names are the contract (``protocol/SPEC.md`` lists
them and ``tests/protocol/test_spec.py`` fails when the two disagree), and a typo in a sender
should fail at the sender, not silently in a reader three processes away.

Why bytes for arrays: a draw list or a load request holds thousands of node ids; numpy arrays as
raw little-endian bytes cost nothing to pack and to read (``np.frombuffer``), and msgpack carries
bytes without copying them into a list. Units are in the field comments and in SPEC.md: times are
seconds on the system monotonic clock, durations in milliseconds, lengths in scene units
(metres for metric datasets), matrices are 16 float64 in row-major order (numpy's ``ravel()``).

Reading is tolerant: :func:`decode` ignores unknown types (returns None) and unknown fields, and
fills missing fields that have defaults; a missing field without a default is a ProtocolError.
"""
from __future__ import annotations

from protocol.envelope import Envelope, ProtocolError
from protocol.message_codec import (REGISTRY, arr, body_of, decode, envelope, field_names,
                                    from_body, message, node_keys, split_keys)
# runtime first: REGISTRY keeps the order the types had in one module (SPEC.md's order)
from protocol.messages_runtime import (Heartbeat, Config, Command, CommandReply, Stop, Pose,
                                       DrawList, Resident, FrameStats, LoadRequest, NodeReady,
                                       SlotRelease, LoaderHello, RenderHello, InputEvent, Action,
                                       Overlay)
from protocol.messages_api import (API_REQUESTS, INTERACTION_REQUESTS, StatusRequest, ConfigGet,
                                   ConfigSet, PoseSet, PathPlay, StatsRequest, ScreenshotRequest,
                                   InputRequest, ShutdownRequest, MeasurePick, MeasureRay,
                                   MeasureDistance, MeasureList, MeasureClear, TransformRequest,
                                   NavigateRequest)

__all__ = ["Envelope", "ProtocolError", "REGISTRY", "arr", "body_of", "decode", "envelope",
    "field_names", "from_body", "message", "node_keys", "split_keys", "Heartbeat", "Config",
    "Command", "CommandReply", "Stop", "Pose", "DrawList", "Resident", "FrameStats", "LoadRequest",
    "NodeReady", "SlotRelease", "LoaderHello", "RenderHello", "InputEvent", "Action", "Overlay",
    "API_REQUESTS", "INTERACTION_REQUESTS", "StatusRequest", "ConfigGet", "ConfigSet", "PoseSet",
    "PathPlay", "StatsRequest", "ScreenshotRequest", "InputRequest", "ShutdownRequest",
    "MeasurePick", "MeasureRay", "MeasureDistance", "MeasureList", "MeasureClear",
    "TransformRequest", "NavigateRequest"]
