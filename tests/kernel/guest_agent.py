"""Guest side: run the host's requests on the virtio-serial port named ``agent`` (stdlib only).

One JSON object a line each way, ``{"id": N, "op": ...}`` in, ``{"id": N, ...}`` out.
Ops: ``ping``; ``run`` (argv, limit in s, env: wait, give rc/out/err); ``spawn`` (argv,
log, env: start in the background, give pid); ``signal`` (pid, sig); ``wait`` (pid,
limit: reap, give rc, or null if it still runs); ``fds`` (pid: the open descriptors,
from /proc/PID/fd); ``read`` (path: a file's text, for sysfs).

Why an agent and not one script per test: hotplug, permissions and fd counts need
steps in the guest between QMP steps on the host.  Everything it runs is the host's
own binaries (the chroot is the host's root), so ``setpriv``, ``chmod``, ``setfacl``
and ``arcball-hid`` are all there.  Blocking reads, no polling loops: under TCG a
busy guest process costs the daemon its CPU.
"""
import glob
import json
import os
import signal
import subprocess
import sys
import time

children = {}


def find_port(name):
    for _ in range(600):
        for d in glob.glob("/sys/class/virtio-ports/*"):
            try:
                with open(d + "/name") as f:
                    if f.read().strip() == name:
                        return "/dev/" + os.path.basename(d)
            except OSError:
                pass
        time.sleep(0.05)
    raise SystemExit("agent: no virtio port named %r" % name)


def handle(req):
    op = req["op"]
    env = dict(os.environ, **req.get("env", {}))
    for key in req.get("unset", []):
        env.pop(key, None)
    if op == "ping":
        return {"uptime": float(open("/proc/uptime").read().split()[0])}
    if op == "run":
        try:
            p = subprocess.run(req["argv"], capture_output=True, text=True, timeout=req.get("limit", 120), env=env)
        except subprocess.TimeoutExpired as exc:
            return {"rc": None, "out": exc.stdout or "", "err": "timeout"}
        return {"rc": p.returncode, "out": p.stdout, "err": p.stderr}
    if op == "spawn":
        log = open(req["log"], "ab", buffering=0)
        p = subprocess.Popen(req["argv"], stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env)
        log.close()
        children[p.pid] = p
        return {"pid": p.pid}
    if op == "signal":
        os.kill(req["pid"], req.get("sig", signal.SIGTERM))
        return {}
    if op == "wait":
        p = children.get(req["pid"])
        if p is None:
            return {"rc": None, "error": "not a child"}
        try:
            rc = p.wait(req.get("limit", 30))
        except subprocess.TimeoutExpired:
            return {"rc": None}
        del children[req["pid"]]
        return {"rc": rc}
    if op == "fds":
        path = "/proc/%d/fd" % req["pid"]
        return {"fds": {n: os.readlink(os.path.join(path, n)) for n in os.listdir(path)}}
    if op == "read":
        with open(req["path"], "rb") as f:
            return {"text": f.read().decode("utf-8", "replace")}
    return {"error": "unknown op %r" % op}


def main():
    port = find_port("agent")
    print("agent: port", port, flush=True)
    buf = b""
    while True:
        # The port reads EOF while no host client is attached to QEMU's chardev.
        fd = os.open(port, os.O_RDWR)
        while True:
            data = os.read(fd, 65536)
            if not data:
                break
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if not line.strip():
                    continue
                req = json.loads(line)
                try:
                    reply = handle(req)
                except Exception as exc:  # the host sees the guest's error, the agent stays up
                    reply = {"error": "%s: %s" % (type(exc).__name__, exc)}
                reply["id"] = req.get("id")
                out = (json.dumps(reply) + "\n").encode()
                while out:
                    out = out[os.write(fd, out):]
        os.close(fd)
        time.sleep(0.1)


if __name__ == "__main__":
    sys.exit(main())
