name: none
source_run: null
online_run: null
updates: 0
