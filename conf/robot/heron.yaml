name: heron
env_id: ShoreFollowing-Heron-v0
n_beams: 256
target_speed: 1.0
