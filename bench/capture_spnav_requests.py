"""Record the bytes real libspnav sends, as seeds of bench/fuzz.py's ``spnav`` target.

    .venv/bin/python bench/capture_spnav_requests.py     # needs cc and libspnav-dev

Compiles tests/data/spnav/spnav_requests.c (every kind of request libspnav
has, once each) against the system's libspnav, runs it with ``SPNAV_SOCKET``
pointing at a socket served here by ``SpnavConnection`` (so each blocking
request gets its answer), and writes what the client sent to
tests/data/corpus/spnav/:

* ``libspnav-v1.bin``: the protocol-1 handshake, then every request;
* ``libspnav-v0-late.bin``: the handshake answered too late (as a busy
  server would), so libspnav falls back to protocol 0 and sends its
  sensitivity as a float.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from arcball_hid.spnav_protocol import DeviceAnswers, SharedConfig, SpnavConnection  # noqa: E402

SOURCE = ROOT / "tests" / "data" / "spnav" / "spnav_requests.c"
OUT = ROOT / "tests" / "data" / "corpus" / "spnav"
ANSWERS = DeviceAnswers(name="ball (firmware_sim trackball)", path="sim", axes=6, buttons=3,
                        usb_id=(0x1209, 0xAB01), dev_type=0)


def capture(binary: Path, workdir: Path, *args: str, late: bool = False) -> bytes:
    path = workdir / "spnav.sock"
    path.unlink(missing_ok=True)
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    server.listen(1)
    got = bytearray()

    def serve() -> None:
        peer, _ = server.accept()
        # late: the handshake is taken as arriving after the deadline (connected at 0, now 1 s).
        conn = SpnavConnection(lambda: ANSWERS, SharedConfig(), connected_at=0.0 if late else None)
        with peer:
            while data := peer.recv(4096):
                got.extend(data)
                conn.receive_data(data, 1.0 if late else None)
                try:
                    peer.sendall(conn.data_to_send())
                except BrokenPipeError:  # the client has what it wanted and left
                    return

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    done = subprocess.run([str(binary), *args], env={**os.environ, "SPNAV_SOCKET": str(path)},
                          capture_output=True, text=True, timeout=30)
    thread.join(10)
    server.close()
    path.unlink()
    if done.returncode != 0:
        raise SystemExit(f"{binary.name} failed: {done.stderr}")
    print(f"{' '.join(args) or 'v1'}: {done.stdout.strip()}; {len(got)} bytes")
    return bytes(got)


def main() -> int:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("no C compiler")
    with tempfile.TemporaryDirectory(prefix="spnav-capture-") as tmp:
        work = Path(tmp)
        binary = work / "spnav_requests"
        subprocess.run([cc, "-std=c99", "-Wall", str(SOURCE), "-o", str(binary), "-lspnav", "-lm"], check=True)
        OUT.mkdir(parents=True, exist_ok=True)
        (OUT / "libspnav-v1.bin").write_bytes(capture(binary, work))
        (OUT / "libspnav-v0-late.bin").write_bytes(capture(binary, work, "--sens", "2.5", late=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
