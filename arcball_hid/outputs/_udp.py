"""A connected, non-blocking UDP socket for the datagram outputs (OSC, OpenTrack).

Connected, so that the kernel hands back the ICMP port-unreachable of a closed
destination port as ECONNREFUSED on a later send: that is how an output knows
nobody listens.  ``send`` never blocks (a full send buffer is reported, not
waited for) and turns every OS error into ``OutputUnavailable``.
"""

from __future__ import annotations

import asyncio
import socket

from arcball_hid.outputs.base import OutputUnavailable


class DatagramSocket:
    """Call order: ``await open(host, port)``, ``send(data)`` any number of times, ``close()``."""

    def __init__(self) -> None:
        self.sock: socket.socket | None = None
        self.where = ""

    async def open(self, host: str, port: int) -> None:
        self.close()
        self.where = f"{host}:{port}"
        try:
            # getaddrinfo on the loop's executor: a name lookup must not stall the device loop.
            infos = await asyncio.get_running_loop().getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except OSError as exc:
            raise OutputUnavailable(f"cannot resolve {host!r}: {exc}") from None
        family, kind, proto, _, address = infos[0]
        sock = socket.socket(family, kind, proto)
        sock.setblocking(False)
        try:
            sock.connect(address)
        except OSError as exc:
            sock.close()
            raise OutputUnavailable(f"{self.where}: {exc.strerror or exc}") from None
        self.sock = sock

    def send(self, data: bytes) -> None:
        if self.sock is None:
            raise OutputUnavailable("not open")
        try:
            self.sock.send(data)
        except ConnectionRefusedError:
            raise OutputUnavailable(f"{self.where}: refused (nothing listens on that port)") from None
        except BlockingIOError:
            raise OutputUnavailable(f"{self.where}: send buffer full") from None
        except OSError as exc:
            raise OutputUnavailable(f"{self.where}: {exc.strerror or exc}") from None

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
