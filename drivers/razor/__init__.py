"""The SparkFun 9DoF Razor IMU with the Razor AHRS firmware v1.4.2: sans-IO codec (IMU output, host commands)."""
