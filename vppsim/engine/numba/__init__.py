"""vppsim.engine.numba."""
