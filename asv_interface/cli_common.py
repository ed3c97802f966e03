"""What every command line of the project shares: log levels, logging setup, the version."""

from __future__ import annotations

import logging
import sys
from importlib import metadata

LOG_LEVELS = ("debug", "info", "warning", "error")


def package_version() -> str:
    """The installed distribution's version (``swarm-gcs``), or the source tree's."""
    try:
        return metadata.version("swarm-gcs")
    except metadata.PackageNotFoundError:
        return "0.1.0+source"


def configure_logging(level: str = "warning") -> None:
    """One line per record on stderr (``LEVEL logger: message``), at ``level`` and above:
    the transports' diagnostics (INFO: links back, refusals; WARNING: reboots, failed
    stream requests) reach the operator instead of being dropped."""
    logging.basicConfig(level=getattr(logging, level.upper(), logging.WARNING),
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr,
                        force=True)
