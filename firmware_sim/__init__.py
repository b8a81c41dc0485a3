"""firmware_sim: a simulated microcontroller that speaks the arcball-hid serial protocol.

The pieces, each its own module (read their docstrings for details):

    firmware_sim.models    Trackball, Encoders, Tablet: HID report descriptors + report packing
    firmware_sim.gestures  make(name, rate_hz, seed, **params) -> Gesture with ground truth
    firmware_sim.faults    Faults(seed, drop=..., corrupt=..., ...): what to break, how often
    firmware_sim.firmware  Firmware(model, gesture, faults): actions() -> wire bytes, .truth,
                           .injected (what was done), .expected (what a reader must count)
    firmware_sim.pty       PtyRunner: runs a Firmware on a real pseudo-terminal (thread), --link
    firmware_sim.capture   write_capture / read_capture: byte streams to files (golden tests)

Quick use from a test or a benchmark::

    from firmware_sim import Firmware, Faults, Trackball, gestures
    fw = Firmware(Trackball(absolute=True), gestures.make("lissajous", 1000, seed=1), Faults(drop=0.1, seed=2))
    wire = fw.stream()            # all bytes; fw.truth.counts[-1] is where the ball really is

Command line: ``python -m firmware_sim --pty [--link PATH]`` or ``--capture FILE``.
"""

from firmware_sim import gestures
from firmware_sim.faults import Faults
from firmware_sim.firmware import Firmware, Stall, Truth, Vanish, Write
from firmware_sim.models import DeviceModel, Encoders, Tablet, Trackball, make_model

__all__ = [
    "DeviceModel", "Encoders", "Faults", "Firmware", "Stall", "Tablet", "Trackball", "Truth",
    "Vanish", "Write", "gestures", "make_model",
]
