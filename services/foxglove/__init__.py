"""The live view: every message of a session on a Foxglove WebSocket server."""
