"""The terminal UI of imu-bridge: a MAVLink client of the bridge (it talks only MAVLink).

``tui.app.run_monitor(url)`` runs the live monitor; ``tui.client.MavlinkClient`` is the link the
screens read. Importing this package imports neither Textual nor the bridge's pipeline.
"""
