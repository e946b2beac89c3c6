"""``--can-log FILE``: every CAN frame of a run, both ways, through python-can's Logger.

The format follows the suffix, as python-can's ``can.Logger`` chooses it: ``.asc``
(Vector ASCII), ``.blf`` (Vector binary), ``.log`` (candump), ``.csv``, and the other
suffixes python-can knows. Frames are stamped in firmware time (seconds, 0 at the
scenario's ``t_s = 0``): in lockstep the tick's time, which is the ``now_us`` the firmware
computed its answer at. Direction is from the rig's side: what the rig (the plant) sent
is ``is_rx=False`` (Tx), what the firmware sent is ``is_rx=True`` (Rx). Any CAN tool
(python-can's ``LogReader``, cantools with ``protocol/pivot.dbc``, Vector tools, candump's
``canplayer``) reads it back.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType

import can

from ..errors import RigError
from .can import FrameDecoder

CHANNEL = "pivot"  # the channel name written in the log


class CanLog:
    """A python-can Logger for one run. ``sent`` and ``received`` take frames; ``close``
    (or the ``with`` block) flushes the file."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if self.path.parent and not self.path.parent.is_dir():
            raise RigError(f"--can-log {self.path}: folder {self.path.parent} does not exist")
        try:
            self._logger = can.Logger(str(self.path))
        except ValueError as e:  # an unknown suffix: python-can names the ones it knows
            raise RigError(f"--can-log {self.path}: {e}") from None
        except OSError as e:
            raise RigError(f"--can-log {self.path}: {e.strerror or e}") from None
        self._decoder = FrameDecoder()
        self.frames = 0

    def _log(self, t_us: int, can_id: int, data: bytes, rx: bool) -> None:
        self._logger.on_message_received(can.Message(
            timestamp=t_us * 1e-6, arbitration_id=can_id, is_extended_id=False,
            data=data, is_rx=rx, channel=CHANNEL))
        self.frames += 1

    def sent(self, t_us: int, can_id: int, data: bytes) -> None:
        self._log(t_us, can_id, data, False)

    def received(self, t_us: int, can_id: int, data: bytes) -> None:
        self._log(t_us, can_id, data, True)

    def sent_wire(self, t_us: int, wire: bytes) -> None:
        """Frames the rig sent as one framed byte string (the lockstep tick's)."""
        for can_id, data in self._decoder.feed(wire):
            self.sent(t_us, can_id, data)

    def close(self) -> None:
        self._logger.stop()

    def __enter__(self) -> CanLog:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
