"""arcball-hid for Blender: drive the active object's rotation, or the 3-D view's, from a device.

Install: Edit > Preferences > Add-ons > Install..., pick the zip of this folder
(``arcball_hid_blender.zip``, see docs/blender.md), enable "arcball-hid".  The
panel is in the 3-D view's sidebar (N), tab "Arcball".

Rules of this add-on:

* Standard library only: Blender's Python has no arcball_hid package; the
  socket client is ``stream.py``, the frame math ``frames.py`` (both usable
  without Blender, and tested without it).
* Never blocks the UI: one ``bpy.app.timers`` function (``tick``) drains the
  non-blocking socket, applies the newest orientation and returns; when the
  daemon goes away it tries again every ``RECONNECT_S`` and subscribes anew.
* Engaging takes the offset (the object's rotation, or the view's, and the
  device's orientation at that moment), so nothing jumps; disengaging leaves
  the object where it is.  Only rotation is driven (the object's rotation
  mode is set to QUATERNION when engaged).
"""

from __future__ import annotations

import time

import bpy

from . import frames
from .stream import Stream

bl_info = {
    "name": "arcball-hid",
    "author": "arcball-hid",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Sidebar > Arcball",
    "description": "Rotate the active object or the view with a trackball, mouse or encoder box "
                   "through the arcball-hid daemon (absolute orientation, no drift)",
    "category": "3D View",
}

TICK_S = 1.0 / 120.0
RECONNECT_S = 0.5


class Session:
    """The add-on's state (one per Blender process): connection, engagement, offsets."""

    def __init__(self) -> None:
        self.stream: Stream | None = None
        self.want_connected = False
        self.status = "disconnected"
        self.next_try = 0.0
        self.engaged = False
        self.target = "OBJECT"
        self.mode = "ABSOLUTE"
        self.device = ""
        self.object_name = ""
        self.q_engage: frames.Quat | None = None  # the device's orientation at engage (first one seen)
        self.rot_engage: frames.Quat = frames.IDENTITY
        self.frame: frames.Quat = frames.FRONT
        self.applied_seq = -1
        self.reconnects = 0

    def connect(self, path: str = "") -> None:
        self.want_connected = True
        self.stream = Stream(path)
        self.next_try = 0.0
        self._try_connect()

    def disconnect(self) -> None:
        self.want_connected = False
        if self.stream is not None:
            self.stream.close()
        self.status = "disconnected"

    def _try_connect(self) -> None:
        assert self.stream is not None
        try:
            self.stream.connect()
        except OSError as exc:
            self.status = f"waiting for the daemon ({exc.strerror or exc})"
            self.next_try = time.monotonic() + RECONNECT_S
            return
        self.status = "connected"

    def engage(self, context, device: str, target: str, mode: str, frame: str = "FRONT") -> None:
        self.device, self.target, self.mode = device, target, mode
        self.engaged = True
        self.q_engage = None  # taken from the next orientation: the offset is at that moment
        self.applied_seq = -1
        if target == "OBJECT":
            obj = context.active_object
            if obj is None:
                self.engaged = False
                raise RuntimeError("no active object")
            self.object_name = obj.name
            if obj.rotation_mode != "QUATERNION":
                obj.rotation_quaternion = obj.matrix_basis.to_quaternion()
                obj.rotation_mode = "QUATERNION"
            self.rot_engage = tuple(obj.rotation_quaternion)
            rv3d = _region_3d(context)
            self.frame = tuple(rv3d.view_rotation) if (frame == "VIEW" and rv3d is not None) else frames.FRONT
        else:
            rv3d = _region_3d(context)
            if rv3d is None:
                self.engaged = False
                raise RuntimeError("no 3-D view")
            self.rot_engage = tuple(rv3d.view_rotation)
        # The device's current orientation, if already known: then engaging moves nothing.
        latest = self.stream.latest.get(device) if self.stream is not None else None
        if latest is not None:
            self.q_engage = latest.q
            self.applied_seq = latest.seq

    def disengage(self) -> None:
        self.engaged = False

    def tick(self, context=None) -> float:
        """The timer: drain the socket, apply the newest orientation.  Returns the next interval."""
        context = context or bpy.context
        if self.want_connected and self.stream is not None:
            if not self.stream.connected:
                if time.monotonic() >= self.next_try:
                    self._try_connect()
                    if self.stream.connected:
                        self.reconnects += 1
            elif not self.stream.poll():
                self.status = "daemon gone; reconnecting"
                self.next_try = time.monotonic() + RECONNECT_S
        if self.engaged and self.stream is not None:
            self._apply(context)
        return TICK_S

    def _apply(self, context) -> None:
        o = self.stream.latest.get(self.device)
        if o is None:
            return
        if self.q_engage is None:
            self.q_engage, self.applied_seq = o.q, o.seq
            return
        if o.seq == self.applied_seq:
            return
        self.applied_seq = o.seq
        if self.target == "OBJECT":
            obj = bpy.data.objects.get(self.object_name)
            if obj is None:
                self.engaged = False
                return
            obj.rotation_quaternion = frames.object_rotation(o.q, self.q_engage, self.rot_engage, self.mode,
                                                             self.frame)
        else:
            rv3d = _region_3d(context)
            if rv3d is not None:
                if self.mode == "RELATIVE":
                    # The change in the view's own axes, from where the view was at engage.
                    rv3d.view_rotation = frames.normalize(frames.mul(
                        self.rot_engage, frames.conj(frames.mul(frames.conj(self.q_engage), o.q))))
                else:
                    rv3d.view_rotation = frames.view_rotation(o.q, self.q_engage, self.rot_engage)


SESSION = Session()


def _region_3d(context):
    """The first 3-D viewport's RegionView3D (also in background mode, where there is no window)."""
    space = getattr(context, "space_data", None)
    if space is not None and getattr(space, "type", "") == "VIEW_3D":
        return space.region_3d
    for screen in bpy.data.screens:
        for area in screen.areas:
            if area.type == "VIEW_3D":
                return area.spaces.active.region_3d
    return None


def tick():
    """bpy.app.timers callback (a plain function: timers hold it by identity)."""
    try:
        return SESSION.tick()
    except Exception as exc:  # a bug here must not kill the timer: Blender would stop calling it
        SESSION.status = f"error: {exc!r}"
        return RECONNECT_S


class ArcballHidSettings(bpy.types.PropertyGroup):
    socket: bpy.props.StringProperty(name="Socket", default="",
                                     description="Daemon socket; empty = $ARCBALL_HID_SOCKET or "
                                                 "$XDG_RUNTIME_DIR/arcball-hid.sock")
    device_name: bpy.props.StringProperty(name="Device", default="",
                                          description="Device name (empty = the first the daemon has)")
    target: bpy.props.EnumProperty(name="Target", items=[("OBJECT", "Active object", "rotate the active object"),
                                                         ("VIEW", "3-D view", "rotate the 3-D view")])
    mode: bpy.props.EnumProperty(name="Mode", items=[
        ("ABSOLUTE", "Absolute", "the device's orientation times the offset at engage, on screen"),
        ("RELATIVE", "Relative", "the device's turn since engage, in the target's own axes")])
    frame: bpy.props.EnumProperty(name="Frame", items=[
        ("FRONT", "Front view", "the device's screen is Blender's Front view (x = X, y = Z)"),
        ("VIEW", "Current view", "the device's screen is the 3-D view as it is at engage")])


class ARCBALLHID_OT_connect(bpy.types.Operator):
    bl_idname = "arcball_hid.connect"
    bl_label = "Connect"
    bl_description = "Connect to the arcball-hid daemon"

    def execute(self, context):
        SESSION.connect(context.window_manager.arcball_hid.socket)
        return {"FINISHED"}


class ARCBALLHID_OT_disconnect(bpy.types.Operator):
    bl_idname = "arcball_hid.disconnect"
    bl_label = "Disconnect"

    def execute(self, context):
        SESSION.disengage()
        SESSION.disconnect()
        return {"FINISHED"}


class ARCBALLHID_OT_engage(bpy.types.Operator):
    bl_idname = "arcball_hid.engage"
    bl_label = "Engage"
    bl_description = "Start driving the target from the device (the offset is taken now)"

    def execute(self, context):
        s = context.window_manager.arcball_hid
        device = s.device_name or (SESSION.stream.devices[0] if SESSION.stream and SESSION.stream.devices else "")
        if not device:
            self.report({"ERROR"}, "no device: connect first")
            return {"CANCELLED"}
        try:
            SESSION.engage(context, device, s.target, s.mode, s.frame)
        except RuntimeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class ARCBALLHID_OT_disengage(bpy.types.Operator):
    bl_idname = "arcball_hid.disengage"
    bl_label = "Disengage"

    def execute(self, context):
        SESSION.disengage()
        return {"FINISHED"}


class ARCBALLHID_PT_panel(bpy.types.Panel):
    bl_label = "arcball-hid"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Arcball"

    def draw(self, context):
        s = context.window_manager.arcball_hid
        col = self.layout.column()
        col.prop(s, "socket")
        row = col.row()
        row.operator("arcball_hid.connect")
        row.operator("arcball_hid.disconnect")
        col.label(text=f"Daemon: {SESSION.status}")
        col.prop(s, "device_name")
        col.prop(s, "target")
        col.prop(s, "mode")
        if s.target == "OBJECT":
            col.prop(s, "frame")
        row = col.row()
        row.operator("arcball_hid.engage")
        row.operator("arcball_hid.disengage")
        col.label(text="Engaged" if SESSION.engaged else "Not engaged")


CLASSES = (ArcballHidSettings, ARCBALLHID_OT_connect, ARCBALLHID_OT_disconnect, ARCBALLHID_OT_engage,
           ARCBALLHID_OT_disengage, ARCBALLHID_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.WindowManager.arcball_hid = bpy.props.PointerProperty(type=ArcballHidSettings)
    if not bpy.app.timers.is_registered(tick):
        bpy.app.timers.register(tick, first_interval=TICK_S, persistent=True)


def unregister():
    if bpy.app.timers.is_registered(tick):
        bpy.app.timers.unregister(tick)
    SESSION.disengage()
    SESSION.disconnect()
    del bpy.types.WindowManager.arcball_hid
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
