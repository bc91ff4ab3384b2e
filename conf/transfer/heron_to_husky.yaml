# Paper §3 "Environment Transfer": Heron environment model + replay, Husky dynamics, offline.
name: heron_to_husky
source_robot: heron
source_run: ???     # a finished PhysDreamer run on the Heron (outputs/...)
online_run: null    # optional Husky run trained online, for the Fig. 5 comparison
updates: 2000
