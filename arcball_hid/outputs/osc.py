"""``osc://HOST:PORT[/PREFIX][?device=NAME&rate=HZ]``: Open Sound Control over UDP.

For live-visuals and music software (TouchDesigner, Max/MSP, Pure Data, VCV
Rack, Resolume, Processing).  Per device and send, one OSC bundle, time-tagged
with the device's time (``t``, seconds, as python-osc writes a time tag:
seconds since the Unix epoch, so a receiver that schedules by time tag sees a
time in the past and dispatches at once), holding three messages:

* ``/PREFIX/DEVICE/quat ffff``: w x y z (unit quaternion, view frame: x right,
  y up, z toward the viewer);
* ``/PREFIX/DEVICE/euler fff``: x y z in degrees, static axes x-y-z
  (R = Rz·Ry·Rx), the numbers ``arcball-hid subscribe --format euler`` prints;
* ``/PREFIX/DEVICE/drag i``: 1 while a drag is in progress, else 0.

PREFIX defaults to ``arcball``; ``rate`` to 60 messages per second per device.
The encoding is python-osc's (``pythonosc.osc_bundle_builder``); this module
only chooses the addresses and arguments.
"""

from __future__ import annotations

import math
from typing import ClassVar

from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from arcball_hid.errors import OutputError
from arcball_hid.outputs._udp import DatagramSocket
from arcball_hid.outputs.base import Output
from arcball_hid.quaternion import euler_xyz
from arcball_hid.reports import Orientation


def _message(address: str, *args: float | int) -> object:
    builder = OscMessageBuilder(address=address)
    for arg in args:
        builder.add_arg(arg, OscMessageBuilder.ARG_TYPE_INT if isinstance(arg, int) else OscMessageBuilder.ARG_TYPE_FLOAT)
    return builder.build()


def bundle_for(o: Orientation, prefix: str) -> bytes:
    """The datagram for one orientation: a bundle of quat, euler and drag (see the module header)."""
    base = f"{prefix}/{o.device}"
    bundle = OscBundleBuilder(o.t_us / 1e6)
    bundle.add_content(_message(f"{base}/quat", *o.q))
    bundle.add_content(_message(f"{base}/euler", *(math.degrees(a) for a in euler_xyz(o.q))))
    bundle.add_content(_message(f"{base}/drag", int(o.dragging)))
    return bundle.build().dgram


class OscOutput(Output):
    SCHEME: ClassVar[str] = "osc"
    GRAMMAR: ClassVar[str] = "osc://HOST:PORT[/PREFIX][?device=NAME&rate=HZ]"
    DEFAULT_RATE: ClassVar[float] = 60.0
    DATAGRAM: ClassVar[bool] = True

    def __init__(self, url: str, **kw) -> None:  # type: ignore[no-untyped-def]
        super().__init__(url, **kw)
        if not self.parts.hostname or self.parts.port is None:
            raise OutputError(f"{url!r}: needs a host and a port (expected {self.GRAMMAR})")
        prefix = self.parts.path.rstrip("/") or "/arcball"
        if any(c in prefix for c in " #*,?[]{}"):
            raise OutputError(f"{url!r}: the prefix may not hold spaces or OSC pattern characters "
                              f"(expected {self.GRAMMAR})")
        self.prefix = prefix
        self._sock = DatagramSocket()

    async def _open(self) -> None:
        await self._sock.open(self.parts.hostname or "", self.parts.port or 0)

    async def _send(self, orientations: list[Orientation]) -> None:
        for o in orientations:
            self._sock.send(bundle_for(o, self.prefix))

    async def _close(self) -> None:
        self._sock.close()


OUTPUT = OscOutput
