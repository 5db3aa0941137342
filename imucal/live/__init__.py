"""The live view of a capture or a replay in Foxglove (docs/live-view.md): a WebSocket server
fed through a bounded queue (``server``), the channels and their encoders (``messages``), the
quaternion filter as a stream (``attitude``), and the replay of a recorded session (``replay``).
The ``foxglove`` package is imported only when a view is started."""
