"""vppsim.analysis."""
