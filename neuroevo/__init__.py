"""neuroevo: massively parallel ENS3 evolution of modular recurrent neurocontrollers
for legged robots, simulated in MuJoCo MJX (and C MuJoCo on CPUs).

See README.md for the user guide and docs/ARCHITECTURE.md for the module contract.
"""
__version__ = "0.1.0"
