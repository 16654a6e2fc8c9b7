"""Figures, statistics and robot GIFs. matplotlib and imageio load only when used."""
