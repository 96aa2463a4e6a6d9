"""The terminal UI of imu-bridge: a MAVLink client of the bridge (it talks only MAVLink).

``tui.app.run_monitor(url)`` runs the live monitor. The link it reads is
``tui.client.MavlinkClient`` (the connection and its reader thread), built from one module per
concern: ``telemetry`` (received state and the ``LinkSnapshot`` screens read), ``heartbeat``,
``rate_meter``, ``statustext``, ``commands``, ``event_log``, ``settings`` and ``mavlink_names``;
``estimator_state`` decodes the bridge's EST_FLAGS. Importing this package imports neither
Textual nor the bridge's pipeline.
"""
