"""Screens of the terminal UI: the live monitor now, calibration walkthroughs later."""
