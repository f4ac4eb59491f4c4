"""vppsim.spec."""
