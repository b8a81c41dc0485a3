"""Capture files: the exact byte stream a firmware writes to its port.

A capture is raw bytes, nothing else, so any tool (``xxd``, ``cat > /dev/pts/N``)
can inspect or replay it.  What produced it is recorded by whoever stores it
(``tests/helpers/golden_serial.py`` keeps the recipe next to each capture).
"""

from __future__ import annotations

from pathlib import Path

from arcball_hid.framing import Decoder, DescriptorRequest
from firmware_sim.firmware import Firmware, Write


def write_capture(path: str | Path, firmware: Firmware) -> int:
    """Run a finite firmware to completion into ``path``; returns the byte count."""
    data = firmware.stream()
    Path(path).write_bytes(data)
    return len(data)


def read_capture(path: str | Path) -> bytes:
    return Path(path).read_bytes()


class CaptureReplay:
    """Plays a capture's bytes to a host, with the Firmware interface PtyRunner drives (gpsfake-style).

    Like the firmware it stands in for, it counts the host's GET_DESCRIPTOR
    requests (``injected["hello_requests"]``) but does not answer them: the
    capture already holds the HELLOs the device sent.  ``chunk`` bytes per write.
    """

    def __init__(self, data: bytes, chunk: int = 512) -> None:
        self.data = data
        self.chunk = chunk
        self.injected = {"hello_requests": 0}
        self.loop = False
        self._host = Decoder(track_sequence=False, direction="host_to_device")

    def receive_data(self, data: bytes) -> None:
        self._host.receive_data(data)
        self.injected["hello_requests"] += sum(
            isinstance(e, DescriptorRequest) for e in self._host.events_received())

    def actions(self):
        for start in range(0, len(self.data), self.chunk):
            yield Write(self.data[start:start + self.chunk], 0)
