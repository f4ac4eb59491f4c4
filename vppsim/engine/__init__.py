"""vppsim.engine."""
