"""The run machinery: the run folder, training (``train``), pretraining, transfer, evaluation,
replay, checkpoints, metrics, building objects from the config, and the ``mode=...`` entry
points (``modes``)."""
