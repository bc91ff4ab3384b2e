backend: tensorboard   # metrics.csv plus TensorBoard event files in the run folder's tb/
