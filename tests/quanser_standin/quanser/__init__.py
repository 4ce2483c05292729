"""A stand-in for Quanser's ``quanser`` package, for labcli's tests only."""
