"""vppsim.store."""
