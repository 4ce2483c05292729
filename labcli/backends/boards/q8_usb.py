"""Quanser Q8-USB: 8 analog outputs of ±10 V, 8 digital outputs (Q8-USB user manual)."""

from labcli.backends.boards import Board

BOARD = Board(name="q8_usb", analog_outputs=8, digital_outputs=8, dac_range=10.0)
