"""The observation layouts `paper-v1` and `paper-v2`, as the Rust builder defines them
(agent/src/observation.rs).

Every number here comes from the native module, which takes it from the constants the builder
writes with, so nothing in the trainer re-types an index or a size. A `paper-v1` vector is two
frames of FRAME_FEATURES features, oldest first: feature ``name`` of now is
``vector[..., current(name)]``, of the step before ``vector[..., previous(name)]``.

A `paper-v2` frame keeps `paper-v1`'s own features (up to the battery, V2_OWN_FEATURES) and
replaces the inbox's mean by V2_MESSAGES slots of V2_MESSAGE_FEATURES (present, forward,
right, up: each neighbour's memory in the drone's body frame, nearest first), two frames
stacked the same way.
"""

from __future__ import annotations

import numpy as np

from . import _native

LAYOUT = _native.OBSERVATION_LAYOUT
#: name -> index within one frame ("agl", "position_east", ..., "has_seed", "battery", ...).
FEATURES: dict[str, int] = dict(_native.OBSERVATION_FEATURES)
FRAME_FEATURES: int = _native.FRAME_FEATURES
FRAME_STACK: int = _native.FRAME_STACK
VECTOR_LEN: int = _native.VECTOR_LEN
#: where the current (newest) frame starts in the vector.
CURRENT_FRAME: int = _native.CURRENT_FRAME
CAMERA_SHAPE: tuple[int, int, int] = tuple(_native.CAMERA_SHAPE)  # (1, rows, columns)
CAMERA_PIXELS: int = _native.CAMERA_PIXELS
HEIGHT_SCALE_M: float = _native.HEIGHT_SCALE_M
POSITION_SCALE_M: float = _native.POSITION_SCALE_M


def current(name: str) -> int:
    """Index of feature ``name`` of the current frame in the stacked vector."""
    return CURRENT_FRAME + FEATURES[name]


def previous(name: str) -> int:
    """Index of feature ``name`` of the older frame (zeros after a reset)."""
    return FEATURES[name]


def current_slice(first: str, last: str) -> slice:
    """The current frame's features ``first`` to ``last``, both included (e.g. a 3-vector)."""
    return slice(current(first), current(last) + 1)


#: "holding a seed" (0 or 1) of the current frame.
HAS_SEED = current("has_seed")
#: battery (0..1) of the current frame.
BATTERY = current("battery")
#: height above ground of the current frame, / HEIGHT_SCALE_M.
AGL = current("agl")
#: the inbox's mean neighbour memory, east, north, up (the current frame's; zeros when empty).
INBOX = current_slice("inbox_east", "inbox_up")


V2_LAYOUT: str = _native.V2_LAYOUT
V2_OWN_FEATURES: int = _native.V2_OWN_FEATURES
V2_MESSAGES: int = _native.V2_MESSAGES
V2_MESSAGE_FEATURES: int = _native.V2_MESSAGE_FEATURES
#: names of one message slot's features, in order ("present", "forward", "right", "up").
V2_MESSAGE_NAMES: tuple[str, ...] = tuple(_native.V2_MESSAGE_NAMES)
V2_FRAME_FEATURES: int = _native.V2_FRAME_FEATURES
V2_VECTOR_LEN: int = _native.V2_VECTOR_LEN
V2_CURRENT_FRAME: int = _native.V2_CURRENT_FRAME

#: layout name -> length of its vector observation.
VECTOR_LENS: dict[str, int] = {LAYOUT: VECTOR_LEN, V2_LAYOUT: V2_VECTOR_LEN}


def vector_len(layout: str) -> int:
    """Length of the vector observation of ``layout``; ValueError for an unknown name."""
    try:
        return VECTOR_LENS[layout]
    except KeyError:
        raise ValueError(f"observation layout {layout!r}: expected one of {sorted(VECTOR_LENS)}") from None


def layout_of_vector_len(n: int) -> str:
    """The layout whose vector has ``n`` features (as the Rust runtime picks it from a model)."""
    for name, length in VECTOR_LENS.items():
        if length == n:
            return name
    raise ValueError(f"no observation layout has a vector of {n} features: {VECTOR_LENS}")


def _frames(frame_features: int) -> list[int]:
    return [f * frame_features for f in range(FRAME_STACK)]


#: `paper-v2`: the own features of both frames, oldest first ([FRAME_STACK * V2_OWN_FEATURES]).
V2_OWN = np.array([start + i for start in _frames(V2_FRAME_FEATURES)
                   for i in range(V2_OWN_FEATURES)], np.int64)
#: `paper-v2`: every message slot's features, by frame, slot and feature
#: ([FRAME_STACK * V2_MESSAGES * V2_MESSAGE_FEATURES]).
V2_SLOTS = np.array([start + V2_OWN_FEATURES + j * V2_MESSAGE_FEATURES + k
                     for start in _frames(V2_FRAME_FEATURES)
                     for j in range(V2_MESSAGES) for k in range(V2_MESSAGE_FEATURES)], np.int64)
#: `paper-v2`: each slot's presence flag, by frame and slot ([FRAME_STACK * V2_MESSAGES]).
V2_PRESENT = V2_SLOTS[V2_MESSAGE_NAMES.index("present")::V2_MESSAGE_FEATURES]
