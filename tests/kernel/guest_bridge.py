"""Guest side: join the virtio-serial port ``arcball`` to the daemon's Unix socket (stdlib only).

After /work/shared/qemu-hid/guest-bridge.py.  One host connection at a time:
while no host client is attached to QEMU's chardev the port polls POLLHUP, so
the bridge waits for the host, then for a daemon on the socket, and carries
bytes both ways until either side goes; then it starts over.  A daemon that
restarts (tests start several in one guest) is found again at the same path.
"""
import os
import select
import socket
import sys
import time

from guest_agent import find_port


def connect(path):
    while True:
        s = socket.socket(socket.AF_UNIX)
        try:
            s.connect(path)
            return s
        except OSError:  # not there yet, or a stale socket of a daemon that stopped
            s.close()
            time.sleep(0.1)


def host_attached(fd):
    return not any(e & select.POLLHUP for _, e in poll_once(fd))


def poll_once(fd):
    p = select.poll()
    p.register(fd, select.POLLIN)
    return p.poll(0)


def carry(fd, s):
    q = select.poll()
    q.register(fd, select.POLLIN)
    q.register(s.fileno(), select.POLLIN)
    while True:
        for f, e in q.poll():
            if f == fd:
                if e & select.POLLIN:
                    try:
                        data = os.read(fd, 65536)
                    except BlockingIOError:
                        continue
                    if not data:
                        return "host gone"
                    s.sendall(data)
                elif e & (select.POLLHUP | select.POLLERR):
                    return "host gone"
            else:
                data = s.recv(65536)
                if not data:
                    return "daemon gone"
                view = memoryview(data)
                while view:
                    try:
                        view = view[os.write(fd, view):]
                    except BlockingIOError:
                        if not host_attached(fd):
                            return "host gone"
                        select.select([], [fd], [], 0.2)


def main():
    sock_path = sys.argv[1]
    path = find_port("arcball")
    fd = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    print("bridge: port", path, flush=True)
    while True:
        if not host_attached(fd):
            time.sleep(0.05)
            continue
        s = connect(sock_path)
        why = carry(fd, s)
        s.close()
        print("bridge:", why, flush=True)
        if why == "daemon gone":
            # The host client still holds the old daemon's stream: wait until it lets go,
            # so a new connection starts with the new daemon's hello.
            while host_attached(fd):
                time.sleep(0.05)


if __name__ == "__main__":
    sys.exit(main())
