"""Heat transfer and phase change (Domaradzki et al. 2014, eq. 1). The particle air
model (eq. 4-6) acts on momentum and lives with the SPH passes, :mod:`icemelt.sph.air`;
heat reads its rest density from there, so ``thermal`` depends on ``sph`` and never
the other way round."""
