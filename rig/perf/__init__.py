"""Measurements behind ``rig bench`` and ``benchmarks/``: each figure with the baseline it is compared to.

``loops`` — loop period error and latency against sleep-paced loops;
``logger`` — log throughput against a one-message-at-a-time writer;
``lockstep`` — simulation speed, compiled plants against the pure-Python path;
``identify`` — the identification of a long sweep log. Nothing here asserts:
speed is measured, never tested, on a shared machine.
"""
