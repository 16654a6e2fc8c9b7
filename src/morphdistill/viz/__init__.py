"""Drawing used by the stages above: robot GIFs from point trajectories (`gif`) and one simulated
episode of a (body, controller) as a GIF (`robots`). matplotlib and imageio load only when used."""
