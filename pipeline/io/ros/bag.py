"""A robot's log opened with ``rosbags`` (no ROS install): ROS 2 MCAP files, rosbag2 folders (sqlite3 or mcap
storage, ``metadata.yaml``) and ROS 1 ``.bag`` files.

:class:`RosBag` lists the topics (name, message type, count) and streams the raw messages of a few topics in log
time order; :meth:`RosBag.decoder` gives the fixed-layout batch decoder of a topic (:mod:`.layout`). Whatever
``rosbags`` raises on a file it cannot read becomes one :class:`~pipeline.errors.LogFormatError` line naming the file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from ...errors import InputError, LogFormatError
from .layout import TopicDecoder

__all__ = ["ROS_SUFFIXES", "RosBag", "TopicInfo", "is_ros_log"]

ROS_SUFFIXES = (".bag", ".mcap", ".db3")


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a log: its message type (``pkg/msg/Name``) and message count."""

    name: str
    msgtype: str
    count: int


def is_ros_log(path: Path) -> bool:
    """A rosbag2 folder, or a file named like a bag (.bag, .mcap, .db3)."""
    return (path.is_dir() and (path / "metadata.yaml").is_file()) or (path.is_file() and path.suffix in ROS_SUFFIXES)


def _reason(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


class RosBag:
    """A ROS 1 or ROS 2 log (a context manager). ``kind``: ``"ros1"``, ``"rosbag2"`` (a folder) or ``"ros2-mcap"``
    / ``"ros2-sqlite3"`` (a storage file on its own)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        self.source = str(path)
        if not self.path.exists():
            raise InputError(f"{self.path}: no such file or directory")
        if self.path.is_dir():
            if not (self.path / "metadata.yaml").is_file():
                raise LogFormatError(f"{self.path}: a directory but not a rosbag2 folder (no metadata.yaml)")
            self.kind = "rosbag2"
        elif self.path.suffix == ".bag":
            self.kind = "ros1"
        elif self.path.suffix in (".mcap", ".db3"):
            self.kind = "ros2-mcap" if self.path.suffix == ".mcap" else "ros2-sqlite3"
        else:
            raise LogFormatError(f"{self.path}: not a ROS log (a .bag file, a .mcap or .db3 file, or a rosbag2 "
                                 "folder with metadata.yaml)")
        try:
            self._reader = AnyReader([self.path])
            self._reader.open()
        except Exception as err:  # rosbags' errors, and struct/yaml/sqlite errors of damaged files
            raise LogFormatError(f"{self.path}: cannot be read as a {self.kind} log: {_reason(err)}") from err
        self.cdr = self.kind != "ros1"
        self.topics: dict[str, TopicInfo] = {}
        for name, info in self._reader.topics.items():
            self.topics[name] = TopicInfo(name, str(info.msgtype or ""), int(info.msgcount))
        self._connections: dict[str, list[Any]] = {}
        for c in self._reader.connections:  # a ROS 1 topic has a connection per publisher
            self._connections.setdefault(c.topic, []).append(c)

    @property
    def typestore(self) -> Any:
        return self._reader.typestore

    def decode_one(self, raw: bytes, msgtype: str) -> Any:
        """One message by ``rosbags``' generic decoder."""
        try:
            return self._reader.deserialize(raw, msgtype)
        except Exception as err:
            raise LogFormatError(f"{self.source}: a {msgtype} message cannot be decoded: {_reason(err)}") from err

    def decoder(self, topic: str) -> TopicDecoder:
        """The batch decoder of ``topic``'s messages."""
        msgtype = self.topics[topic].msgtype
        store = self._reader.typestore

        def deserialize(raw: bytes) -> Any:
            return store.deserialize_cdr(raw, msgtype) if self.cdr else store.deserialize_ros1(raw, msgtype)

        return TopicDecoder(topic, msgtype, store.fielddefs, deserialize, self.cdr, self.source)

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, log_time_ns, raw)`` of the messages on ``topics``, in log time order."""
        conns = [c for t in topics for c in self._connections.get(t, [])]
        if not conns:
            return
        try:
            for conn, t, raw in self._reader.messages(connections=conns):
                yield conn.topic, int(t), bytes(raw)
        except LogFormatError:
            raise
        except Exception as err:
            raise LogFormatError(f"{self.source}: reading stopped: {_reason(err)}") from err

    @property
    def duration_ns(self) -> int:
        return int(self._reader.duration)

    def close(self) -> None:
        try:
            self._reader.close()
        except Exception:  # closing a reader that failed half-way: nothing more to release
            return

    def __enter__(self) -> RosBag:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
