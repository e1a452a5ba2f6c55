"""Weakly compressible multi-fluid SPH (Mueller et al. 2003; Domaradzki et al. 2014 eq. 2-6),
including the particle air model (eq. 4-6, :mod:`icemelt.sph.air`)."""
