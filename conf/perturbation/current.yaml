name: current
damping_scale: 1.0
current_speed: 0.4
current_direction: null  # null: drawn per episode from the env's seeded RNG
