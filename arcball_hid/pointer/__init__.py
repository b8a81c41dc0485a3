"""The pointer stage, pure: decoded reports in, orientations out.

In the order a report flows: ``tracker`` (exact integer counts; the device
kinds), ``coords`` (typed coordinate spaces), ``filters`` (dead band + 1-euro),
``clutch`` (when a drag begins and ends), ``cursor`` (the planar cursor and its
drags), ``constraints`` (which axis set a drag is constrained to), ``encoders``
(dials turning about their own axes), then ``pipeline``, which runs them and
the Arcball.  ``settings`` holds their frozen settings.  Nothing here reads a
clock, a file or the config loader: time comes in on every report.
"""
