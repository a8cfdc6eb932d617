"""Simulated quadrotor, wide stereo rig and obstacle worlds (PyBullet). Imports nothing from hil/ or avoidance/."""
