"""vppsim.report."""
