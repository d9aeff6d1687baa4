"""The static pattern projector on a serial line: wire protocol (SPEC.md), pure codec, driver.

Public API::

    from firmware_interface.projector import ProjectorDriver, ProjectorStatus, ProjectorError
    from firmware_interface.projector.emulator import serve_emulator, FaultSpec

The emulator module is not imported here, so ``python -m firmware_interface.projector.emulator``
runs it cleanly. Never imports edge; stdlib + pyserial only.
"""

from firmware_interface.projector.codec import Decoder, ProjectorProtocolError, encode
from firmware_interface.projector.driver import (
    STATUS_JSON_SCHEMA,
    ProjectorCounters,
    ProjectorDriver,
    ProjectorPort,
    ProjectorStatus,
    SerialPort,
)
from firmware_interface.projector.errors import (
    ProjectorError,
    ProjectorLinkDown,
    ProjectorNack,
    ProjectorTimeout,
    ProjectorVersionError,
)

__all__ = [
    "STATUS_JSON_SCHEMA",
    "Decoder",
    "ProjectorCounters",
    "ProjectorDriver",
    "ProjectorError",
    "ProjectorLinkDown",
    "ProjectorNack",
    "ProjectorPort",
    "ProjectorProtocolError",
    "ProjectorStatus",
    "ProjectorTimeout",
    "ProjectorVersionError",
    "SerialPort",
    "encode",
]
