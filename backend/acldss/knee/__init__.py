"""The knee engine: model file, compiled model, forces, and the two solvers."""
