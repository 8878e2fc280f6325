"""One exception family for the whole project, and the warning a damaged log raises.

Every error a user can provoke with bad input is an :class:`FbidError`; the CLI turns it into one
line and a non-zero exit code. Messages say what would have worked (the valid names, the shapes
that were expected) and name the file, byte offset or channel at fault.

Exit codes (``fbid``, ``fbid-sim``)::

    0    success (a damaged log that could still be read replays with warnings: exit 0)
    1    fbid batch: some logs failed
    2    InputError: bad arguments or input values; an output exists (no --force); a log without frames
    3    ModelError: the robot description cannot be turned into a model, or data and model disagree
    4    LogFormatError: the log is not readable as an fbid MCAP log (missing channel included)
    5    OutputError: an output cannot be written (directory missing or unwritable, disk full)
    130  interrupted (SIGINT, or SIGTERM for fbid-sim): a recording is closed properly and kept
    141  the output pipe was closed early (``fbid inspect LOG | head -1``): quiet, no traceback

A log that can be read only in part (truncated, a corrupt chunk skipped, its summary missing) is no
error: the reader reads what is intact and issues a :class:`LogDamageWarning` per problem, which the
CLI prints as one line each (``fbid: warning: ...``) and the replay summary lists.
"""

from __future__ import annotations

__all__ = [
    "DegenerateContactsError",
    "FbidError",
    "InputError",
    "LogDamageWarning",
    "LogFormatError",
    "MissingChannelError",
    "ModelError",
    "ModelMismatchError",
    "OutputError",
    "OutputExistsError",
    "UnknownNameError",
    "ViewerWarning",
]


class FbidError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code: int = 2


class InputError(FbidError, ValueError):
    """An array argument has the wrong shape, a non-finite value or an invalid value."""


class ModelError(FbidError):
    """The robot description cannot be turned into a model (unparsable URDF, bad spec)."""

    exit_code = 3


class UnknownNameError(ModelError, KeyError):
    """A joint, link, frame or contact name the model does not have."""

    def __init__(self, kind: str, name: str, valid: list[str] | tuple[str, ...]) -> None:
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        shown = ", ".join(self.valid[:40]) + (" ..." if len(self.valid) > 40 else "")
        super().__init__(f"unknown {kind} {name!r}; valid {kind}s: {shown}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class ModelMismatchError(ModelError):
    """Data and model disagree (for example the log's nv and the model's nv)."""


class DegenerateContactsError(FbidError):
    """A contact configuration the requested operation cannot handle."""


class LogFormatError(FbidError):
    """A log file is not readable as the format it claims to be."""

    exit_code = 4


class MissingChannelError(LogFormatError):
    """A channel (topic) the operation needs is not in the log."""


class OutputExistsError(InputError, FileExistsError):
    """An output file exists and overwriting it was not asked for (``--force``)."""


class OutputError(FbidError):
    """An output cannot be written: its directory is missing or unwritable, or the disk is full."""

    exit_code = 5


class LogDamageWarning(UserWarning):
    """A log is damaged but readable in part: truncated, a corrupt chunk skipped, no summary, meshes removed.

    The message names the file and the byte offset, and says what was lost (bytes, a time range).
    """


class ViewerWarning(UserWarning):
    """A live viewer cannot be reached or went away (the address named); the other outputs are written as usual."""
