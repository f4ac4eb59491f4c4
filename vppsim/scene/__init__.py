"""vppsim.scene."""
