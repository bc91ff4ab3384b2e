# Dreamer with x concatenated to the laser embedding (the obvious stronger baseline): the
# Dreamer baseline of conf/agent/dreamer.yaml with use_proprio.
defaults:
  - dreamer
  - _self_
name: dreamer_proprio
model:
  use_proprio: true
