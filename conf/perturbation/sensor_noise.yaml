name: sensor_noise
proprio_noise: 0.05
laser_noise: 0.1
laser_dropout: 0.05
