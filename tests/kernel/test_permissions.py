"""Permissions on real device nodes: devtmpfs makes /dev/hidrawN and /dev/input/eventN
root-only (0600), as a system without the udev rule does.  A daemon run as an unprivileged
user cannot open them and says so, pointing to the udev rule (docs/hid.md); once the node
has the access the rule gives, the same daemon opens it by itself."""

from __future__ import annotations

from kernel_helpers import (
    IDENTITY_Q, MOUSE, mouse_ball, mouse_drag, predict, same_rotation, wait_devices, wait_orientation, write_config,
)

NOBODY = 65534  # uid and gid of nobody/nogroup in the host's passwd, which the guest shares
RULE = "configs/70-arcball-hid.rules"


def test_an_unprivileged_daemon_points_to_the_udev_rule_and_opens_the_node_once_allowed(shared_guest, nodes):
    g, m = shared_guest, nodes[MOUSE]
    config = write_config(g, "nobody.toml", {"mh": (f"hidraw:{m.hidraw}", "mouse"),
                                             "me": (f"evdev:{m.event}?grab=0", "mouse")})
    client = g.ensure_daemon(["--config", str(config)], user=NOBODY)
    assert client.status()["pid"] == g.daemon.pid
    devs = wait_devices(client, lambda d: all("permission denied" in d[n]["reason"] for n in ("mh", "me")),
                        "refused for permission")
    for name, node in (("mh", m.hidraw), ("me", m.event)):
        assert devs[name]["state"] == "disconnected"
        assert f"permission denied on {node}" in devs[name]["reason"] and RULE in devs[name]["reason"]
    assert "permission denied" in g.daemon.log_text() and RULE in g.daemon.log_text()
    try:
        # What the rule gives the user at the seat (uaccess: an ACL); with no ACL tools on
        # this host, the same access as group ownership: rw for the daemon's group.
        for node in (m.hidraw, m.event):
            assert g.run(["chgrp", str(NOBODY), node])[0] == 0
            assert g.run(["chmod", "0660", node])[0] == 0
        wait_devices(client, lambda d: d["mh"]["state"] == d["me"]["state"] == "connected", "connected once allowed")
        for name in ("mh", "me"):
            client.reset(name)
        x, y = mouse_drag(g.qmp, "mouse0", [(20, 20)] * 20)
        expected = predict(IDENTITY_Q, mouse_ball(0, 0), mouse_ball(x, y), wrap=True)
        assert same_rotation(wait_orientation(client, "mh", expected), wait_orientation(client, "me", expected))
    finally:
        for node in (m.hidraw, m.event):  # the shared guest's other tests expect the kernel's modes
            g.run(["chgrp", "0", node])
            g.run(["chmod", "0600", node])
        g.stop_daemon()
