"""The core layer, the lowest: the controller record and its tick (``controller``), genomes
(``network``), the CPG ring (``cpg``), the controller file format (``export``) and its C++
(``cpp``), the machinery of the run config's sections and the network section (``config``), the
choice of MJX physics (``physics``) and file helpers (``files``). Imports nothing of the
layers above (simulation, evolution, analysis, run); see docs/ARCHITECTURE.md.
"""
