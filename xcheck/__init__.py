"""xcheck: cross-check SPH (LAMMPS) against mesh CFD (OpenFOAM) on one microchannel scene.

The shared vocabulary lives here: the scene (`xcheck.scene`), the result record and run
directories (`xcheck.record`) and unit conversions (`xcheck.units`). Method code lives in
`sph_case`, `foam_cases`, `meshes`; the comparison layer in `comparison`.
"""
