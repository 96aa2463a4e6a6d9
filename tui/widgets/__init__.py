"""Widgets of the terminal UI: readouts of MAVLink values, the rate table, the log.

Each readout formats one part of a ``tui.telemetry.LinkSnapshot`` with a pure ``*_lines``
function (snapshot in, text lines out), so the wording can be tested without a terminal.
"""
