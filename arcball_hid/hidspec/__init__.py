"""The HID spec's vocabulary, pure: descriptors, fields, decoding, hid-recorder files.

No I/O happens here (``recording.parse`` reads a file; everything else takes bytes).
Named ``hidspec`` so it is not confused with hidapi's ``hid`` module.
"""

from arcball_hid.hidspec.descriptor import HidField, HidReport, ReportDescriptor, ReportType

__all__ = ["HidField", "HidReport", "ReportDescriptor", "ReportType"]
