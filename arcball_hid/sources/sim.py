"""``sim[?gesture=NAME&device=trackball|encoders|tablet&rate=HZ&seed=N&...]``: the firmware simulator, in-process.

    sim                                   a trackball looping the "demo" gesture at 1000 Hz
    sim?gesture=rest                      a trackball lying still
    sim?device=encoders&encoders=3&gesture=circle&rate=250
    sim?device=trackball&absolute=1&drop=0.1&fault_seed=3      wrapping counters, 10% frames lost
    sim?gesture=circle&g_radius=300&g_hz=2                     gesture parameters take a g_ prefix

Nothing is short-circuited: ``firmware_sim`` runs in a background thread
writing to a real pseudo-terminal (``firmware_sim.pty.PtyRunner``), and this
source reads that pty through the real ``serial:`` source, so the daemon sees
exactly what a USB-serial device would give it.  Options are those of
``firmware_sim.spec`` (device, gesture, rate, seed, loop [default 1 here],
absolute, cpi, wheel, encoders, cpr, report_id, any fault and fault_seed,
g_<gesture parameter>) plus ``realtime`` (1: pace reports at the device
rate, the default; 0: as fast as the reader takes them) and ``speed`` (time
scale when real-time).  Counters are the serial source's; what the simulator
injected is in ``.firmware.injected``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

from arcball_hid.errors import SourceError
from arcball_hid.framing import COUNTER_NAMES
from arcball_hid.reports import DeviceInfo, RawReport
from arcball_hid.sources.base import Source
from arcball_hid.sources.serial import SerialSource
from firmware_sim import gestures
from firmware_sim.pty import PtyRunner
from firmware_sim.spec import OPTION_NAMES, make_firmware, parse_bool


def _gesture_params() -> set[str]:
    names = set()
    for script in gestures._SCRIPTS.values():
        names.update(p for p in inspect.signature(script).parameters if p not in ("rate_hz", "rng"))
    return names


class SimSource(Source):
    SCHEME = "sim"
    GRAMMAR = "sim[?gesture=NAME&device=trackball|encoders|tablet&rate=HZ&seed=N&...]"
    OPTIONS = {name: str for name in OPTION_NAMES}
    OPTIONS.update({f"g_{name}": str for name in _gesture_params()})
    OPTIONS.update({"realtime": parse_bool, "speed": float})

    def __init__(self, url: str) -> None:
        super().__init__(url)
        firmware_options = {k: v for k, v in self.options.items() if k not in ("realtime", "speed")}
        try:
            self.firmware = make_firmware(firmware_options, record=False, loop_default=True)
        except ValueError as exc:
            raise SourceError(f"{url!r}: {exc} (expected {self.GRAMMAR})") from None
        self.realtime: bool = self.options.get("realtime", True)
        self.speed: float = self.options.get("speed", 1.0)
        if not self.speed > 0:
            raise SourceError(f"{url!r}: speed must be > 0 (expected {self.GRAMMAR})")
        self.runner: PtyRunner | None = None
        self.serial: SerialSource | None = None
        self.counters.update(dict.fromkeys(COUNTER_NAMES, 0))

    @property
    def pty_path(self) -> str:
        """The simulator's pty slave (empty before the first connect)."""
        return self.runner.path if self.runner is not None else ""

    async def _connect(self) -> DeviceInfo:
        if self.runner is None:
            self.runner = PtyRunner(self.firmware, realtime=self.realtime, speed=self.speed)
            path = self.runner.start()
            self.serial = SerialSource(f"serial:{path}")
        assert self.serial is not None
        return await self.serial._connect()

    async def _read(self) -> list[RawReport]:
        assert self.serial is not None, "_read before _connect"
        try:
            return await self.serial._read()
        finally:
            self._sync_counters()

    def deliver_to(self, sink: Callable[[list[RawReport]], None] | None) -> bool:
        """Push delivery through the serial source (see ``SerialSource.deliver_to``)."""
        serial = self.serial
        if serial is None:
            return False
        if sink is None:
            return serial.deliver_to(None)

        def push(reports: list[RawReport]) -> None:
            self.counters["reports"] += len(reports)
            self._sync_counters()
            sink(reports)

        return serial.deliver_to(push)

    async def _disconnect(self) -> None:
        if self.serial is not None:
            await self.serial._disconnect()
            self._sync_counters()

    async def close(self) -> None:
        """Stop reading, then stop the simulator thread and close its pty."""
        await super().close()
        if self.runner is not None:
            self.runner.stop()

    def _sync_counters(self) -> None:
        if self.serial is not None:
            for name in COUNTER_NAMES:
                self.counters[name] = self.serial.counters[name]


SOURCE = SimSource
