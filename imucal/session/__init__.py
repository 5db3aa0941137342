"""The session format: imucal's MCAP recordings (records, schema, reader, writer, the in-memory
session). Layout documented in docs/session-format.md."""
