"""The axis tables the pointer-stage tests build pipelines and trackers from, declared once.

What a decoder would hand the pointer stage (``PointerDecoder.axes``) for each
kind of device, without a descriptor: relative 16-bit counts, wrapping 16-bit
absolute counters, absolute tablets (square, with unequal sides, with a physical
size), and a box of three relative encoders.
"""

from __future__ import annotations

from arcball_hid.reports import AxisInfo

#: relative X/Y, 16-bit (a mouse or trackball)
REL = {"dx": AxisInfo("dx", True, -32767, 32767), "dy": AxisInfo("dy", True, -32767, 32767)}
#: absolute X/Y counters that wrap at the 16-bit range (a firmware counting without end)
CTR = {"x": AxisInfo("x", False, -32768, 32767, wrap=True), "y": AxisInfo("y", False, -32768, 32767, wrap=True)}
#: an absolute tablet, 0..4000 on both axes
TAB = {"x": AxisInfo("x", False, 0, 4000), "y": AxisInfo("y", False, 0, 4000)}
#: an absolute tablet whose logical ranges differ (0..32767 by 0..16383) and no physical size
TAB_WIDE = {"x": AxisInfo("x", False, 0, 32767), "y": AxisInfo("y", False, 0, 16383)}
#: firmware_sim's tablet: 0..32767 on both axes over a physical 216 x 135 mm
TAB_MM = {"x": AxisInfo("x", False, 0, 32767, physical_min=0, physical_max=216),
          "y": AxisInfo("y", False, 0, 32767, physical_min=0, physical_max=135)}
#: three relative 8-bit encoders
ENC = {f"dial{i}": AxisInfo(f"dial{i}", True, -127, 127) for i in range(3)}
