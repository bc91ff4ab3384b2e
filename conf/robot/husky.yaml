name: husky
env_id: ShoreFollowing-Husky-v0
n_beams: 256
target_speed: 0.8
