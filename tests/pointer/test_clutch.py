"""Drag sessions: button held (mouse) or the automatic clutch (trackball)."""

from __future__ import annotations

from arcball_hid.pointer.clutch import BEGIN, END, Clutch
from arcball_hid.config import DragSettings


def test_button_mode_drags_while_held():
    c = Clutch(DragSettings(mode="button", buttons=(1, 3)))
    assert c.update(0, (), True, 50) is None          # motion without a button: hover
    assert c.update(1, (2,), False, 0) is None        # a button that does not drag
    assert c.update(2, (2, 3), False, 0) == BEGIN
    assert c.update(3, (3,), True, 5) is None and c.dragging
    assert c.tick(10**9) is None                       # rest never ends a button drag
    assert c.update(4, (), False, 0) == END and not c.dragging


def test_clutch_motion_after_rest_begins_rest_ends():
    c = Clutch(DragSettings(mode="clutch", rest_ms=250, start_counts=3))
    assert c.update(0, (), True, 2) is None            # below start_counts
    assert c.update(1000, (), True, 3) == BEGIN
    assert c.update(2000, (), True, 9) is None
    assert c.update(200_000, (), False, 9) is None     # 198 ms of rest: still dragging
    assert c.tick(251_999) is None
    assert c.tick(252_000) == END
    assert c.tick(400_000) is None


def test_clutch_rest_time_is_a_setting():
    c = Clutch(DragSettings(mode="clutch", rest_ms=10, start_counts=1))
    assert c.update(0, (), True, 1) == BEGIN
    assert c.update(10_000, (), False, 1) == END


def test_cancel():
    c = Clutch(DragSettings(mode="clutch", start_counts=1))
    c.update(0, (), True, 5)
    c.cancel()
    assert not c.dragging and c.tick(10**9) is None


def test_motion_after_the_rest_time_does_not_carry_the_rested_drag_on():
    """The drag rested rest_ms before this report: it ended then, whatever the report moved."""
    c = Clutch(DragSettings(mode="clutch", rest_ms=250, start_counts=3))
    assert c.update(0, (), True, 5) == BEGIN
    assert c.update(100_000, (), True, 9) is None      # motion: the rest starts again here
    assert c.rest_end() == 350_000
    assert c.update(350_000, (), True, 20) == END      # 250 ms later: ended, this motion is no part of it
    assert not c.dragging and c.rest_end() is None
    assert c.update(350_001, (), True, 20) == BEGIN    # the next report's motion begins the next drag


def test_rest_end_only_for_a_clutch_drag():
    assert Clutch(DragSettings(mode="clutch")).rest_end() is None
    b = Clutch(DragSettings(mode="button", buttons=(1,)))
    b.update(0, (1,), True, 0)
    assert b.dragging and b.rest_end() is None
