"""Screens of the terminal UI: ``monitor.MonitorScreen``, the live view of a running bridge."""
