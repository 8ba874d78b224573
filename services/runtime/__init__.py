"""What every pcvr service process stands on: the service base (run file, control socket,
heartbeats), the framing of envelopes on ZeroMQ sockets, and the user-error type of the CLI.

Why its own layer: the four services (loader, lod, render, interaction) import this and
``protocol`` only; the launcher supervises them and may import them, never the other way round
(import-linter's layers contract in pyproject.toml).
"""
