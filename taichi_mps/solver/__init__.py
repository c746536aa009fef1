"""The solver: settings (declared once), parameters, the step kernels, the pressure system,
health checks and policy, time stepping and the simulation that orchestrates them; and
``ops``, the numpy-in/numpy-out operator API."""
