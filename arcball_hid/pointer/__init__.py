"""The pointer stage, pure: decoded reports in, orientations out.

In the order a report flows: ``tracker`` (exact integer counts), ``coords``
(typed coordinate spaces), ``filters`` (dead band + 1-euro), ``clutch`` (when a
drag begins and ends), then ``pipeline``, which runs them and the Arcball.
``settings`` holds their frozen settings.  Nothing here reads a clock, a file
or the config loader: time comes in on every report.
"""
