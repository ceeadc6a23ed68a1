"""Crazyflie I/O: cflib link, log blocks, app-channel packet, and a virtual Crazyflie."""
