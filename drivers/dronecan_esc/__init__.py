"""DroneCAN (UAVCAN v0) ESCs on a CAN bus: sans-IO codec, the rig device for all ESCs, the ESC nodes' emulator."""
