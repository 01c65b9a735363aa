"""The built-in simulator: worlds, robots, a planar pinhole renderer, lidar and ground truth.

It runs lock-step on a simulated clock. Perception and control plug in as plain Python objects.
"""
