"""Vehicle design tools (thesis ch. 4)."""
