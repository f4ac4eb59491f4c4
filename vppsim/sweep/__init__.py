"""vppsim.sweep."""
