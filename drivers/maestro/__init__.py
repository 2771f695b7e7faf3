"""The Pololu Maestro servo controller: compact-protocol sans-IO codec, rig device, device emulator."""
