"""Corrected cheap methods: the slab physics, the discrete-ordinates table, the two-stream field."""
