"""Quanser Q4 (PCI): 4 analog outputs of ±10 V, 16 digital I/O (Q4 user manual)."""

from labcli.backends.boards import Board

BOARD = Board(name="q4", analog_outputs=4, digital_outputs=16, dac_range=10.0)
