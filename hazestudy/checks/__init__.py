"""Checks of the engines: adding-doubling validation, the integrator check, the slab scenes they render."""
