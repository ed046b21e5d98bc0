"""Simulation: firmware emulators and the fake-serial harness (emulator*.py, faults.py,
pty_link.py, virtual_time.py), the scene renderer (render*.py) and the world model."""
