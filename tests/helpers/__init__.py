"""What the tests share: the daemon in a subprocess, socket clients and servers,
firmware on a pty, the golden serial replays.  ``tests/devices/`` declares the
test devices."""
