"""arcball-hid: any pointing device as a 3-D orientation controller.

Public names only; see README.md for the tour of the package.
"""

__version__ = "0.1.0"
