# SPDX-License-Identifier: Apache-2.0
"""rosbags typestore with every message type the FCEV graph records.

ROS 2 Jazzy's standard types come with rosbags; ``fcev_msgs`` (and any other package
found in the ament index) are parsed from the ``.msg`` files installed in its share
directory, and their RIHS01 type hashes are taken from the ``.json`` type descriptions
that rosidl generated, so a bag written with this store carries the same hashes as one
written by ``ros2 bag record``.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = ['MessageTypeError', 'fcev_msg_dir', 'fcev_typestore', 'message_definition']


class MessageTypeError(LookupError):
    """A message type is neither in ROS 2 Jazzy's standard set nor installed."""


def _share_dir(package: str) -> Path:
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError, LookupError):
        source = Path(__file__).resolve().parents[2] / package
        if (source / 'msg').is_dir():
            return source
        raise MessageTypeError(
            f'message package {package!r} is not installed (source install/setup.bash)'
        ) from None


def fcev_msg_dir() -> Path:
    """Directory of the ``fcev_msgs`` ``.msg`` files: ``share/fcev_msgs/msg`` of the
    installed workspace, else ``src/fcev_msgs/msg`` of this source tree."""
    directory = _share_dir('fcev_msgs') / 'msg'
    if not any(directory.glob('*.msg')):
        raise MessageTypeError(f'no .msg files in {directory}')
    return directory


@lru_cache(maxsize=1)
def fcev_typestore() -> Typestore:
    """Typestore of ROS 2 Jazzy plus the ``fcev_msgs`` types (built once, on first use)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(fcev_msg_dir().glob('*.msg')):
        types.update(
            get_types_from_msg(path.read_text(encoding='utf-8'), f'fcev_msgs/msg/{path.stem}')
        )
    store.register(types)
    return store


@lru_cache(maxsize=None)
def message_definition(msgtype: str) -> tuple[str, str]:
    """``(msgdef, rihs01)`` of ``pkg/msg/Name`` as rosbag2 stores them.

    The hash comes from rosidl's generated type description when the package is
    installed, otherwise from rosbags' computation (identical for standard types).
    """
    store = fcev_typestore()
    if msgtype not in store.types:
        raise MessageTypeError(f'unknown message type {msgtype!r}')
    msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
    package, _, name = msgtype.split('/')
    rihs01 = store.hash_rihs01(msgtype)
    try:
        desc = json.loads((_share_dir(package) / 'msg' / f'{name}.json').read_text())
    except (MessageTypeError, OSError, ValueError):
        return msgdef, rihs01
    for item in desc.get('type_hashes', []):
        if item.get('type_name') == msgtype:
            rihs01 = item['hash_string']
    return msgdef, rihs01
