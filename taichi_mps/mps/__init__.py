"""MPS discretisation: kernel weights and lattice constants, the guarded small-matrix
inverse, and the operators (one ``ti.func`` per equation)."""
