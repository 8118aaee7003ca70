"""MJCF hands for the hand-level planner.

Built-in hands, written for this project and shipped as package data
(``gqjax/hands/*.xml``): :func:`parallel_jaw` and :func:`three_finger`.
External hands load through :func:`load_hand` (any MJCF path plus the names
of its fingertip sites, e.g. a MuJoCo Menagerie model) and
:func:`shadow_hand` (the Shadow Hand of ../shared/hands).
"""

from gqjax.hands.kinematics import HandArrays, HandPose, hand_arrays, hand_forward
from gqjax.hands.loader import (BUILTIN_HANDS, Hand, builtin_path, builtin_xml, load_hand,
                                parallel_jaw, shadow_hand, three_finger)

__all__ = [
    "BUILTIN_HANDS",
    "Hand",
    "HandArrays",
    "HandPose",
    "builtin_path",
    "builtin_xml",
    "hand_arrays",
    "hand_forward",
    "load_hand",
    "parallel_jaw",
    "shadow_hand",
    "three_finger",
]
