"""imu-bridge: MPU-9250 frames in, calibrated IMU data and fused attitude out over MAVLink."""

__version__ = "0.1.0"
