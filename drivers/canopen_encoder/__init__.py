"""CANopen absolute encoders (CiA 406 objects): object dictionary ``encoder.eds``, sans-IO codec, rig device, node emulator."""
