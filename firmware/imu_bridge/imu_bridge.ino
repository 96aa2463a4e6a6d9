// imu_bridge: MPU-9250 (+ AK8963) on an Arduino Nano, streaming the binary protocol of
// firmware/PROTOCOL.md at 500000 baud.
//
// Wiring: SDA -> A4, SCL -> A5, INT -> D2 (optional: without it the firmware polls INT_STATUS),
// VCC -> 3.3V, GND -> GND. Build with the Arduino IDE (board "Arduino Nano") or `make -C firmware`.
// The behaviour lives in imu_bridge_app.cpp; the drivers in mpu9250.cpp, ak8963.cpp and
// i2c_bus.cpp; the framing in protocol.c; the serial link in host_link.cpp.
#include <Arduino.h>
#include <Wire.h>

#include "imu_bridge_app.h"

static ImuBridgeApp app;

void setup() { app.begin(); }

void loop() { app.run(); }
