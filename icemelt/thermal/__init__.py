"""Heat transfer, phase change and the particle air model (Domaradzki et al. 2014, eq. 1, 4-6)."""
