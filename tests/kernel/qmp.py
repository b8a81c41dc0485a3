"""QMP, the QEMU Machine Protocol, for the tests: input events and USB hotplug.

Replies and asynchronous events share one stream, so this reads its own lines
(``socket.makefile`` breaks after a timeout) and keeps the events it passes in
``events``.  Input goes to one device by its QOM id: QMP's ``input-send-event``
names a display, so ``display`` maps each pointer to the display its console is
(the guest binds them with usb-hid's ``display=``).  Consecutive input commands
are at least ``SPACING_S`` apart:
QEMU's HID queue holds 16 events and the guest polls the device every 8-10 ms,
so events sent faster are merged or lost.
"""

from __future__ import annotations

import json
import socket
import time

SPACING_S = 0.012
ABS_MAX = 0x7FFF  # QEMU's absolute axis range (INPUT_EVENT_ABS_MAX)


class QmpError(RuntimeError):
    """QEMU answered a command with an error (its class and description in the message)."""


class Qmp:
    def __init__(self, path: str, timeout: float = 30.0) -> None:
        self.timeout = timeout
        self.events: list[dict] = []
        self.display: dict[str, str] = {}  # pointer's QOM id -> its display's id
        self._buf = b""
        self._last_input = 0.0
        self._sock = socket.socket(socket.AF_UNIX)
        deadline = time.monotonic() + timeout
        while True:
            try:
                self._sock.connect(path)
                break
            except (FileNotFoundError, ConnectionRefusedError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self._message(time.monotonic() + timeout)  # the greeting
        self.command("qmp_capabilities")

    def close(self) -> None:
        self._sock.close()

    def _message(self, deadline: float) -> dict:
        while b"\n" not in self._buf:
            self._sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                chunk = self._sock.recv(65536)
            except TimeoutError:
                raise TimeoutError("no QMP message in time") from None
            if not chunk:
                raise ConnectionError("QEMU closed the QMP socket")
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return json.loads(line)

    def command(self, name: str, **arguments):
        msg = {"execute": name, **({"arguments": arguments} if arguments else {})}
        self._sock.sendall(json.dumps(msg).encode() + b"\n")
        deadline = time.monotonic() + self.timeout
        while True:
            reply = self._message(deadline)
            if "event" in reply:
                self.events.append(reply)
            elif "error" in reply:
                raise QmpError(f"{name}: {reply['error']}")
            elif "return" in reply:
                return reply["return"]

    def wait_event(self, name: str, timeout: float = 30.0, **data) -> dict:
        """The first event ``name`` whose data contains ``data`` (kept ones first)."""
        deadline = time.monotonic() + timeout
        while True:
            for i, ev in enumerate(self.events):
                if ev["event"] == name and all(ev.get("data", {}).get(k) == v for k, v in data.items()):
                    return self.events.pop(i)
            self.events.append(self._message(deadline))

    # -- input ------------------------------------------------------------------
    def send(self, device: str, *events: dict) -> None:
        wait = self._last_input + SPACING_S - time.monotonic()
        if wait > 0:
            time.sleep(wait)  # pacing, not waiting for a condition: see SPACING_S
        self.command("input-send-event", device=self.display.get(device, device), events=list(events))
        self._last_input = time.monotonic()

    def move(self, device: str, dx: int = 0, dy: int = 0) -> None:
        """Relative motion (usb-mouse); QEMU splits more than 127 counts into several reports."""
        ev = [{"type": "rel", "data": {"axis": "x", "value": dx}}] if dx else []
        ev += [{"type": "rel", "data": {"axis": "y", "value": dy}}] if dy else []
        self.send(device, *ev)

    def move_abs(self, device: str, x: int, y: int) -> None:
        """Absolute position (usb-tablet), 0..ABS_MAX on both axes."""
        self.send(device, {"type": "abs", "data": {"axis": "x", "value": x}},
                  {"type": "abs", "data": {"axis": "y", "value": y}})

    def press(self, device: str, button: str = "left") -> None:
        self.send(device, {"type": "btn", "data": {"down": True, "button": button}})

    def release(self, device: str, button: str = "left") -> None:
        self.send(device, {"type": "btn", "data": {"down": False, "button": button}})

    def scroll(self, device: str, clicks: int) -> None:
        """Wheel clicks (+ up, - down), each a press and release of QEMU's wheel button."""
        button = "wheel-up" if clicks > 0 else "wheel-down"
        for _ in range(abs(clicks)):
            self.send(device, {"type": "btn", "data": {"down": True, "button": button}},
                      {"type": "btn", "data": {"down": False, "button": button}})

    # -- hotplug ----------------------------------------------------------------
    def device_del(self, qom_id: str, timeout: float = 30.0) -> None:
        """Unplug and wait until QEMU says it is gone (DEVICE_DELETED)."""
        self.command("device_del", id=qom_id)
        self.wait_event("DEVICE_DELETED", timeout, device=qom_id)

    def device_add(self, driver: str, qom_id: str, bus: str = "xhci.0", **props) -> None:
        self.command("device_add", driver=driver, id=qom_id, bus=bus, **props)
