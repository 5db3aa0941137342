"""Chunk compression and sample layout of a session file by name (a light module for the
command line's choices). The MCAP compression field is "lz4", "zstd" or "" (none);
docs/session-format.md."""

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


class Layout(str, Enum):
    """How a session stores its samples (docs/session-format.md, "The block layout")."""

    BLOCKS = "blocks"
    SAMPLES = "samples"


def mcap_compression(compression: Compression | str | None) -> str | None:
    """The MCAP name of a chosen compression, None (the layout's default) when none was."""
    return None if compression is None else Compression(compression).mcap_name
