"""Linear algebra: the matrix-free PCG and its preconditioners (one module each:
``jacobi``, ``ssor``, ``twolevel``), each an object with ``prepare`` and ``apply``."""
