"""Guest side: run the host's requests on the virtio-serial port named ``agent`` (stdlib only).

One JSON object a line each way, ``{"id": N, "op": ...}`` in, ``{"id": N, ...}`` out.
Ops: ``ping``; ``run`` (argv, limit in s, env, unset, cwd: a program, waited for: rc/out/err);
``cli`` (below); ``signal`` (pid, sig); ``wait`` (pid, limit: reap a ``cli`` child, give rc,
or null if it still runs); ``fds`` (pid: the open descriptors, from /proc/PID/fd);
``read`` (path: a file's text, for sysfs).

``cli`` (argv, log, unset, env, user, cwd, wait) runs ``arcball-hid ARGV`` forked from
this process, which imported the package once at start: under TCG a Python start
with numpy costs 5-10 s, a fork a few milliseconds.  The child is the command as its
entry point runs it (``arcball_hid.cli.main``), with its own environment, user and
working directory, and tempfile's cached temp dir cleared (the parent never asked for
one; a command must find its own).  ``wait`` true: give rc/out (stdout+stderr, from
``log``) when it ends; else give its pid at once.

Why an agent and not one script per test: hotplug, permissions and fd counts need
steps in the guest between QMP steps on the host.  Everything it runs is the host's
own binaries (the chroot is the host's root), so ``chmod``, ``chgrp`` and ``od`` are there.  Blocking reads, no polling loops: under TCG a
busy guest process costs the daemon its CPU.
"""
import glob
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import traceback

children = set()  # pids of the commands forked by cli, until reaped


def find_port(name):
    for _ in range(600):
        for d in glob.glob("/sys/class/virtio-ports/*"):
            try:
                with open(d + "/name") as f:
                    found = f.read().strip()
            except OSError:  # a port still being set up has no name yet: look again below
                continue
            if found == name:
                return "/dev/" + os.path.basename(d)
        time.sleep(0.05)
    raise SystemExit("agent: no virtio port named %r" % name)


def exit_code(status):
    return os.waitstatus_to_exitcode(status)


def fork_cli(argv, log, unset, env, user, cwd):
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid:
        return pid
    rc = 1
    try:
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.closerange(3, 1024)  # not the agent's port: the command must not hold it
        for key in unset:
            os.environ.pop(key, None)
        os.environ.update(env)
        tempfile.tempdir = None
        if user is not None:
            os.setgroups([])
            os.setgid(user)
            os.setuid(user)
        if cwd:
            os.chdir(cwd)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.argv = ["arcball-hid", *argv]
        from arcball_hid.cli import main as cli_main
        rc = cli_main(argv)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(rc or 0)


def handle(req):
    op = req["op"]
    env = dict(os.environ, **req.get("env", {}))
    for key in req.get("unset", []):
        env.pop(key, None)
    if op == "ping":
        return {"uptime": float(open("/proc/uptime").read().split()[0])}
    if op == "run":
        try:
            p = subprocess.run(req["argv"], capture_output=True, text=True, timeout=req.get("limit", 120), env=env,
                               cwd=req.get("cwd"))
        except subprocess.TimeoutExpired as exc:
            return {"rc": None, "out": exc.stdout or "", "err": "timeout"}
        return {"rc": p.returncode, "out": p.stdout, "err": p.stderr}
    if op == "cli":
        pid = fork_cli(req["argv"], req["log"], req.get("unset", []), req.get("env", {}), req.get("user"),
                       req.get("cwd"))
        if not req.get("wait"):
            children.add(pid)
            return {"pid": pid}
        rc = exit_code(os.waitpid(pid, 0)[1])
        with open(req["log"], "rb") as f:
            return {"rc": rc, "out": f.read().decode("utf-8", "replace")}
    if op == "signal":
        os.kill(req["pid"], req.get("sig", signal.SIGTERM))
        return {}
    if op == "wait":
        pid = req["pid"]
        if pid not in children:
            return {"rc": None, "error": "not a child"}
        deadline = time.monotonic() + req.get("limit", 30)
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                children.discard(pid)
                return {"rc": exit_code(status)}
            if time.monotonic() >= deadline:
                return {"rc": None}
            time.sleep(0.05)
    if op == "fds":
        path = "/proc/%d/fd" % req["pid"]
        return {"fds": {n: os.readlink(os.path.join(path, n)) for n in os.listdir(path)}}
    if op == "read":
        with open(req["path"], "rb") as f:
            return {"text": f.read().decode("utf-8", "replace")}
    return {"error": "unknown op %r" % op}


def preload():
    """Import what every command needs, once, before any fork (see ``cli``)."""
    from arcball_hid import cli, daemon  # noqa: F401 - imported for the forks
    from arcball_hid.sources import evdev, hidraw  # noqa: F401

    cli.build_parser()  # imports every command module
    import hidraw as hidapi_hidraw  # noqa: F401


def main():
    preload()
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
