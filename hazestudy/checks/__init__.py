"""Checks of the engines: adding-doubling validation, the integrator check, 3-D haze against the C++ grid medium and the flux balance (and the study's suite of them), the slab scenes they render."""
