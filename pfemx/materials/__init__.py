"""Constitutive kernels on numpy arrays: Neo-Hookean law, J2 radial return, hardening laws."""
