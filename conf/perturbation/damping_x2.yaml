name: damping_x2
damping_scale: 2.0
current_speed: 0.0
current_direction: null  # null: drawn per episode from the env's seeded RNG
