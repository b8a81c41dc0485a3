"""Runs inside real Blender for test_blender_addon.py (not collected: no test_ prefix).

    blender -b --factory-startup --python tests/clients/blender_driver.py -- ADDON.zip

Reads one JSON command per line on stdin, answers one ``ABH> {json}`` line on
stdout (Blender prints its own lines too).  Waiting commands call the add-on's
own timer function (``arcball_hid_blender.tick``, which ``bpy.app.timers`` calls
in an interactive Blender; in background mode no event loop runs the timers)
until their condition holds, or answer ``{"ok": false, "why": "timeout"}``.
"""

import json
import sys
import time
import traceback

import bpy

ZIP = sys.argv[sys.argv.index("--") + 1]
addon = None


def reply(**kw):
    print("ABH> " + json.dumps(kw), flush=True)


def tick_until(pred, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        addon.tick()
        if pred():
            return True
        time.sleep(0.002)  # a poll interval between ticks, as the UI timer has one
    return False


def state():
    s = addon.SESSION
    obj = bpy.context.view_layer.objects.active
    rv3d = addon._region_3d(bpy.context)
    latest = {k: {"seq": v.seq, "q": list(v.q)} for k, v in (s.stream.latest.items() if s.stream else [])}
    return {"status": s.status, "engaged": s.engaged, "applied_seq": s.applied_seq, "reconnects": s.reconnects,
            "object": obj.name if obj else None, "rot": list(obj.rotation_quaternion) if obj else None,
            "rotation_mode": obj.rotation_mode if obj else None,
            "view": list(rv3d.view_rotation) if rv3d else None, "latest": latest,
            "devices": s.stream.devices if s.stream else []}


def run(cmd):
    global addon
    op = cmd["op"]
    if op == "install":
        bpy.ops.preferences.addon_install(filepath=ZIP, overwrite=True)
        bpy.ops.preferences.addon_enable(module="arcball_hid_blender")
        import arcball_hid_blender

        addon = arcball_hid_blender
        return {"ok": True, "timer": bpy.app.timers.is_registered(addon.tick),
                "panel": hasattr(bpy.types, "ARCBALLHID_PT_panel"), "file": addon.__file__}
    wm = bpy.context.window_manager
    if op == "connect":
        wm.arcball_hid.socket = cmd["socket"]
        bpy.ops.arcball_hid.connect()
        ok = tick_until(lambda: addon.SESSION.status == "connected" and addon.SESSION.stream.devices, 20)
        return {"ok": ok, **state()}
    if op == "engage":
        wm.arcball_hid.device_name = cmd["device"]
        wm.arcball_hid.target = cmd["target"]
        wm.arcball_hid.mode = cmd["mode"]
        wm.arcball_hid.frame = cmd.get("frame", "FRONT")
        result = bpy.ops.arcball_hid.engage()
        # The offset is taken from the device's orientation at engage: wait until it is known.
        ok = tick_until(lambda: addon.SESSION.q_engage is not None, 10)
        return {"ok": ok and "FINISHED" in result, **state()}
    if op == "disengage":
        bpy.ops.arcball_hid.disengage()
        return {"ok": True, **state()}
    if op == "wait_seq":
        dev, seq = cmd["device"], cmd["seq"]
        ok = tick_until(lambda: (addon.SESSION.stream.latest.get(dev) is not None
                                 and addon.SESSION.stream.latest[dev].seq >= seq), cmd.get("timeout", 20))
        addon.tick()
        return {"ok": ok, **state()}
    if op == "wait_status":
        ok = tick_until(lambda: addon.SESSION.status.startswith(cmd["status"]), cmd.get("timeout", 20))
        return {"ok": ok, **state()}
    if op == "state":
        addon.tick()
        return {"ok": True, **state()}
    if op == "disable":
        bpy.ops.preferences.addon_disable(module="arcball_hid_blender")
        return {"ok": True, "timer": bpy.app.timers.is_registered(addon.tick)}
    return {"ok": False, "why": f"unknown op {op}"}


for line in sys.stdin:
    line = line.strip()
    if not line:
        continue
    cmd = json.loads(line)
    if cmd["op"] == "quit":
        reply(ok=True)
        break
    try:
        reply(**run(cmd))
    except Exception:  # report to the test, which fails on ok=false with the traceback
        reply(ok=False, why=traceback.format_exc())
