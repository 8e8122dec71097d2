"""Bench hardware loop (igen run): lifecycle, estimation, backends."""
