"""Typed exceptions. Flight conditions are returned as flags; these are for errors a user or caller made
or for a link that cannot go on. Every message is one line that names what was wrong and where."""

from __future__ import annotations


class OffboardError(Exception):
    """Base class: the CLI prints ``str(exc)`` as a one-line error and exits non-zero."""


class ConfigError(OffboardError):
    """A plan or configuration value is missing, mistyped or out of range (message names file/table/key)."""


class ConnectionUrlError(OffboardError):
    """A connection URL could not be parsed."""


class NoVehicle(OffboardError):
    """No PX4 autopilot heartbeat arrived within the connect timeout."""


class LogError(OffboardError):
    """A flight log could not be read or written."""
