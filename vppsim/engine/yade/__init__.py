"""vppsim.engine.yade."""
