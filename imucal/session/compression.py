"""Chunk compression of a session file by name (a light module for the command line's choices).
The MCAP compression field is "lz4", "zstd" or "" (none); docs/session-format.md."""

from __future__ import annotations

from enum import Enum


class Compression(str, Enum):
    LZ4 = "lz4"
    ZSTD = "zstd"
    NONE = "none"

    @property
    def mcap_name(self) -> str:
        """The name in the MCAP chunk record ("" for uncompressed)."""
        return "" if self is Compression.NONE else self.value
