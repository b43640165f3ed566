"""The observation layout `paper-v1`, as the Rust builder defines it (agent/src/observation.rs).

Every number here comes from the native module, which takes it from the constants the builder
writes with, so nothing in the trainer re-types an index or a size. The vector is two frames
of FRAME_FEATURES features, oldest first: feature ``name`` of now is
``vector[..., current(name)]``, of the step before ``vector[..., previous(name)]``.
"""

from __future__ import annotations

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
