"""Backends: the virtual IP02 (``sim``) and the Quanser HIL board (``quanser``).

Every backend speaks SI units at the runner boundary (m, rad, V, s) and reports raw
encoder counts; nothing here imports hardware libraries at module level.
"""
