"""Own maps and paths: data, planner, networks, training, selection, devices, figures, towns."""
