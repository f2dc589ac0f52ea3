"""The ppsr_msgs definitions for the bag side (rosbags), read from the very ``.msg`` files.

No rclpy here: offline tools register the project's message types in a rosbags typestore from the
``.msg`` files of ``msg_defs/ppsr_msgs`` (source tree) or of an installed ``share/ppsr_msgs/msg``.
"""

from __future__ import annotations

import os
import sys
from functools import cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = ['MESSAGES', 'msg_dir', 'typestore']

MESSAGES = ('Action', 'Belief', 'GroundTruth', 'TactilePressures')

_SOURCE_MSG_DIR = Path(__file__).resolve().parent.parent / 'msg_defs' / 'ppsr_msgs' / 'msg'


def _candidates() -> list[Path]:
    dirs = [_SOURCE_MSG_DIR]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share' / 'ppsr_msgs' / 'msg')
    dirs.append(Path(sys.prefix) / 'share' / 'ppsr_msgs' / 'msg')
    return dirs


def msg_dir() -> Path:
    """The directory holding ``Action.msg`` etc.: the source tree first, then installed copies.

    Raises:
        FileNotFoundError: when no candidate holds all the messages.
    """
    for d in _candidates():
        if all((d / f'{name}.msg').is_file() for name in MESSAGES):
            return d
    tried = ', '.join(str(d) for d in _candidates())
    raise FileNotFoundError(f'ppsr_msgs .msg files not found (tried {tried})')


@cache
def typestore(directory: str | None = None) -> Typestore:
    """A ROS 2 Jazzy typestore with the ppsr_msgs messages registered from their ``.msg`` files.

    Args:
        directory: where the ``.msg`` files are; :func:`msg_dir` when omitted.
    """
    d = Path(directory) if directory else msg_dir()
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in MESSAGES:
        types.update(get_types_from_msg((d / f'{name}.msg').read_text(), f'ppsr_msgs/msg/{name}'))
    store.register(types)
    return store
