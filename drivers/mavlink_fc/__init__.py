"""A MAVLink 2 flight controller as the rig's IMU and ESC output: sans-IO codec (pymavlink), host device, FC emulator."""
