"""CMA-ES training of the SNNs (workstation only: needs torch, numba and evotorch)."""
