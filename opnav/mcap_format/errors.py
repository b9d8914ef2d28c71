"""Errors, warnings and skip records of the MCAP dataset format.

A file that cannot be read at all (not MCAP, no opnav metadata) raises :class:`DatasetError`.
Damage that costs some frames (a corrupted chunk, a truncated tail, a bad message) is an
expected failure: the reader records a :class:`SkippedFrame` and goes on.
"""

from __future__ import annotations

from dataclasses import dataclass


class DatasetError(Exception):
    """The file is not a readable opnav dataset; the message names the file and the problem."""


class DatasetWarning(UserWarning):
    """Something in the file was ignored or lost (unknown topic, damaged chunk, truncated tail)."""


@dataclass(frozen=True)
class SkippedFrame:
    """One exposure (or a damaged stretch of file) the reader could not turn into a Frame.

    ``t_ns``: log time of the exposure, or None when unknown (e.g. a truncated tail).
    ``index``: frame index from ``/camera/exposure`` when it could be read, else None.
    ``topic``: the topic whose message was bad, or "" for damage to the file itself.
    ``reason``: full message naming the file, topic and log time.
    """

    t_ns: int | None
    index: int | None
    topic: str
    reason: str

    def __str__(self) -> str:
        return self.reason
