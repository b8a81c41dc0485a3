"""The running service: the daemon, its device runners, the Unix-socket server,
the state file, systemd integration and log formatting.

The daemon wires sources (input) through the pointer stage to the socket
server and the outputs (``arcball_hid.outputs``); asyncio lives here and in
the sources, nowhere below.
"""
