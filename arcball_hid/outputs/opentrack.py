"""``opentrack://HOST[:PORT][?device=NAME&rate=HZ]``: OpenTrack's "UDP over network" input.

One 48-byte datagram per send: six little-endian doubles ``x, y, z, yaw,
pitch, roll``, what opentrack's ``tracker-udp`` reads (``double[6]`` in the
order of its ``Axis`` enum: TX, TY, TZ, Yaw, Pitch, Roll).  The translation is
zero; the angles are in degrees.  PORT defaults to 4242 (opentrack's), ``rate``
to 250 Hz (the rate opentrack's own pipeline runs at), ``device`` to the first
device that publishes (one pose per destination).

The angles read the orientation as a head pose the way opentrack's SteamVR
tracker reads a headset (``tracker-steamvr/steamvr.cpp``, ``matrix_to_euler``):
our view frame is OpenVR's (x right, y up, z toward the viewer), and for the
rotation matrix R of q

    yaw   = atan2(R[2][0], R[0][0])     positive: the head turns right
    pitch = atan2(-R[1][2], R[1][1])    positive: the head looks up
    roll  = asin(R[1][0])               positive: counter-clockwise as seen from behind

so a rotation by +a about the view's y axis is yaw = -a, about x pitch = +a,
about z roll = +a.  The head here looks along -z (into the screen), as an
OpenVR headset does: a drag to the right, which turns the object's front (+z)
to the viewer's right, turns that head to its left.  OpenTrack's Options ->
Output can invert any axis.
"""

from __future__ import annotations

import math
import struct
from typing import ClassVar

from arcball_hid.errors import OutputError
from arcball_hid.outputs._udp import DatagramSocket
from arcball_hid.outputs.base import Output
from arcball_hid.quaternion import quat_to_matrix
from arcball_hid.reports import Orientation

DEFAULT_PORT = 4242
_POSE = struct.Struct("<6d")  # x, y, z, yaw, pitch, roll


def pose_degrees(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """``(yaw, pitch, roll)`` in degrees, opentrack's convention (see the module header)."""
    r = quat_to_matrix(q)
    yaw = math.atan2(r[2][0], r[0][0])
    pitch = math.atan2(-r[1][2], r[1][1])
    roll = math.asin(max(-1.0, min(1.0, r[1][0])))  # rounding may step just past +-1
    return (math.degrees(yaw), math.degrees(pitch), math.degrees(roll))


def datagram_for(o: Orientation) -> bytes:
    return _POSE.pack(0.0, 0.0, 0.0, *pose_degrees(o.q))


class OpenTrackOutput(Output):
    SCHEME: ClassVar[str] = "opentrack"
    GRAMMAR: ClassVar[str] = "opentrack://HOST[:PORT][?device=NAME&rate=HZ]"
    DEFAULT_RATE: ClassVar[float] = 250.0
    DATAGRAM: ClassVar[bool] = True

    def __init__(self, url: str, **kw) -> None:  # type: ignore[no-untyped-def]
        super().__init__(url, **kw)
        if not self.parts.hostname:
            raise OutputError(f"{url!r}: needs a host (expected {self.GRAMMAR})")
        if self.parts.path not in ("", "/"):
            raise OutputError(f"{url!r}: takes no path (expected {self.GRAMMAR})")
        self._sock = DatagramSocket()

    async def _open(self) -> None:
        await self._sock.open(self.parts.hostname or "", self.parts.port or DEFAULT_PORT)

    async def _send(self, orientations: list[Orientation]) -> None:
        if self.device is None:
            # One pose per destination: the first device to publish is the one from now on.
            self.device = orientations[0].device
        for o in orientations:
            if o.device == self.device:
                self._sock.send(datagram_for(o))

    async def _close(self) -> None:
        self._sock.close()


OUTPUT = OpenTrackOutput
