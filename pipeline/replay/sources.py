"""Which source reads a log: fbid's own MCAP logs (:class:`~pipeline.io.fbid_source.FbidLogSource`) or a robot's
ROS log (:class:`~pipeline.state.source.RobotLogSource`: ROS 2 MCAP, rosbag2 folder, ROS 1 bag).

``source="auto"`` (default): an MCAP file with fbid's metadata record is an fbid log; any other MCAP file, a
``.bag``, a ``.db3`` or a rosbag2 folder is a robot's log. ``"ros"`` reads even an fbid log by its standard topics
only (what a robot would have logged); ``"fbid"`` insists on fbid's format.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from ..errors import LogFormatError
from ..io.container import McapFile
from ..io.fbid_source import FbidLogSource
from ..io.ros.bag import is_ros_log
from ..io.schema import METADATA_NAME, URDF_ATTACHMENT
from ..io.source import FrameSource
from ..state.source import RobotLogOptions, RobotLogSource

__all__ = ["is_fbid_log", "log_kind", "open_source"]


def is_fbid_log(path: Path) -> bool:
    """An MCAP file whose preamble (or summary) holds fbid's metadata record."""
    if not path.is_file() or path.suffix == ".bag" or path.suffix == ".db3":
        return False
    with warnings.catch_warnings():  # a damaged fbid log says so when it is opened for the replay
        warnings.simplefilter("ignore")
        try:
            f = McapFile(path)
        except LogFormatError:
            return True  # not readable as MCAP at all: the fbid reader's message says why
        try:
            metadata, _ = f.preamble(METADATA_NAME, URDF_ATTACHMENT)
        except LogFormatError:
            return True  # an MCAP file damaged before its metadata: the fbid reader says what is wrong
        finally:
            f.close()
    return metadata is not None


def log_kind(path: Path, options: RobotLogOptions) -> str:
    """``"fbid"`` or ``"ros"``: how ``path`` is read with ``options``."""
    if options.source != "auto":
        return options.source
    if path.is_file() and path.suffix not in (".bag", ".db3") and is_fbid_log(path):
        return "fbid"
    return "ros" if is_ros_log(path) else "fbid"


def open_source(path: str | Path, options: RobotLogOptions | None = None) -> FrameSource:
    """The source of ``path`` (see the module docstring)."""
    path = Path(path)
    options = options or RobotLogOptions()
    if log_kind(path, options) == "ros":
        if options.source == "auto" and path.suffix == ".mcap" and not (options.feet or options.profile):
            raise LogFormatError(f"{path}: no {METADATA_NAME!r} metadata record, so not an fbid log; to replay it as "
                                 "a robot's ROS log give its feet: --feet FRAME[:point|:6d] ... or --profile FILE")
        return RobotLogSource(path, options)
    return FbidLogSource(path)
