"""Widgets of the terminal UI: readouts of MAVLink values, the rate table, the log.

Each readout formats one part of a ``tui.client.LinkSnapshot``; the calibration screens reuse
them next to their own widgets.
"""
