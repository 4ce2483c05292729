"""labcli: the Quanser IP02 control labs from one command.

Design on the model, run on the real rig or the virtual IP02, record every run in an
HDF5 file and compare what the model predicted with what was measured.
"""

__version__ = "0.1.0"
